"""The workflow engine behind ``gcomreg run``: YAML workflows of gcomreg steps.

* :mod:`~gcomreg.workflow.schema` — the file schema (``gcomreg-workflow/1``), structure checks;
* :mod:`~gcomreg.workflow.plan` — variables, profiles, matrix expansion, paths, command lines,
  the dependency graph (pure planning; :mod:`~gcomreg.workflow.graph` holds the graph maths);
* :mod:`~gcomreg.workflow.state`, :mod:`~gcomreg.workflow.hashing` — the skipping rule;
* :mod:`~gcomreg.workflow.executors`, :mod:`~gcomreg.workflow.worker` — local process pool and
  Dask; what runs inside a worker;
* :mod:`~gcomreg.workflow.runner` — the scheduling loop, failure isolation, provenance;
* :mod:`~gcomreg.workflow.batch` — one run per subject of a CSV, the summary table.

The reference for workflow authors is docs/workflows.md; python steps receive a
:class:`StepContext`. Nothing here imports click or rich: the command line
(:mod:`gcomreg.cli.run`) supplies the subcommand catalog and draws the progress.
"""

from gcomreg.workflow.errors import Issue, WorkflowError, WorkflowValidationError
from gcomreg.workflow.plan import Plan, PlannedStep, plan_run
from gcomreg.workflow.runner import RunReporter, RunResult, StepResult, execute, preview
from gcomreg.workflow.schema import SCHEMA, WorkflowSpec, load_workflow
from gcomreg.workflow.worker import StepContext

__all__ = [
    "SCHEMA",
    "Issue",
    "Plan",
    "PlannedStep",
    "RunReporter",
    "RunResult",
    "StepContext",
    "StepResult",
    "WorkflowError",
    "WorkflowSpec",
    "WorkflowValidationError",
    "execute",
    "load_workflow",
    "plan_run",
    "preview",
]
