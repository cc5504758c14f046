"""Report steps of the paper's three studies (``workflows/*.yaml``), run by ``gcomreg run``.

Each module has a ``report(ctx)`` function for a workflow ``python:`` step: it reads the files
the workflow's command steps wrote, computes the paper's tables, draws its figures and writes
``report.md`` and ``results.json`` (docs/formats.md). Orchestration only: the numbers come from
``gcomreg.metrics``, the figures from ``gcomreg.report``, the files through ``gcomreg.io``.
"""
