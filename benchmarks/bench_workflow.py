"""Workflow runner overheads: per step on the local pool and on Dask, skipping, start-up.

Trivial python steps (each writes one small file) isolate what the runner itself costs:
planning, the skipping decision, sending the step to a worker, capturing its output,
hashing its output and rewriting the state. The estimate rows compare one real
``estimate`` step (24³ phantom pair) run by the workflow with the same command run
in-process by ``gcomreg.cli.main.main``.
"""

from __future__ import annotations

import sys
import tempfile
import textwrap
import time
from pathlib import Path

from timing import md_table

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

N_STEPS = 40


def _workflow(folder: Path, n: int) -> Path:
    from workflow_helpers import write_steps

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "trivial_steps_bench.py").write_text(
        textwrap.dedent("""
        from gcomreg.io.atomic import atomic_write_text

        def touch(ctx):
            atomic_write_text(ctx.outputs["out"], str(ctx.params["k"]))
    """)
    )
    return write_steps(
        folder,
        f"""
          - id: t
            python: trivial_steps_bench:touch
            matrix: {{k: {list(range(n))}}}
            params: {{k: "${{k}}"}}
            outputs: {{out: "t/${{k}}.txt"}}
    """,
        name="bench.yaml",
    )


def _run(wf: Path, out: Path, executor) -> float:  # type: ignore[no-untyped-def]
    from gcomreg.cli.catalog import ClickCatalog
    from gcomreg.cli.main import cli
    from gcomreg.workflow import execute, load_workflow, plan_run

    t0 = time.perf_counter()
    plan = plan_run(load_workflow(wf), out_dir=out, catalog=ClickCatalog(cli))
    with executor:
        results = execute([plan], executor=executor)
    assert results[0].ok
    return time.perf_counter() - t0


def run() -> str:
    from gcomreg.workflow.executors import DaskExecutor, LocalExecutor

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        wf = _workflow(d, N_STEPS)
        one = _workflow(d / "one", 1)
        # start-up: the first pool of the process also starts the forkserver (CLI preloaded)
        first = _run(one, d / "o1", LocalExecutor(1, preload=("gcomreg.cli.main",)))
        again = _run(one, d / "o2", LocalExecutor(1, preload=("gcomreg.cli.main",)))
        rows.append(["one step, first pool of the process (forkserver start)", first, ""])
        rows.append(["one step, a new pool", again, ""])
        for jobs in (1, 2):
            t = _run(wf, d / f"j{jobs}", LocalExecutor(jobs, preload=("gcomreg.cli.main",)))
            rows.append([f"{N_STEPS} trivial steps, local pool, --jobs {jobs}", t, 1000 * t / N_STEPS])
        t = _run(wf, d / "j1", LocalExecutor(1))
        rows.append([f"{N_STEPS} steps all up to date (no-op run)", t, 1000 * t / N_STEPS])
        try:
            import distributed
        except ImportError:
            distributed = None
        if distributed is not None:
            cluster = distributed.LocalCluster(
                n_workers=2,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=40,
            )
            try:
                t_connect = time.perf_counter()
                ex = DaskExecutor(cluster.scheduler_address)
                t_connect = time.perf_counter() - t_connect
                t = _run(wf, d / "dask", ex)
                rows.append(["connect to a Dask scheduler", t_connect, ""])
                rows.append(
                    [
                        f"{N_STEPS} trivial steps on Dask (LocalCluster, 2 workers)",
                        t,
                        1000 * t / N_STEPS,
                    ]
                )
            finally:
                cluster.close()
        rows.extend(_estimate_rows(d))
    table = md_table(["what", "total (s)", "per step (ms)"], rows)
    return (
        "## Workflow runner overheads\n\n"
        "What `gcomreg run` itself costs, from trivial python steps (each writes one small file): "
        "planning, the skipping decision, the hand-off to a worker process, output capture, "
        "output hashing and the state rewrite. One run each (wall clock, including planning). "
        "The estimate rows compare one 24³ `estimate --refine` step run by the workflow with "
        "the same command line run in-process.\n\n" + table + "\n"
    )


def _estimate_rows(d: Path) -> list[list[object]]:
    from workflow_helpers import write_pair, write_steps

    from gcomreg.cli.main import main
    from gcomreg.workflow.executors import LocalExecutor

    ref, mov, _ = write_pair(d / "data")
    inputs, args = f"{{reference: {ref}, moving: [{mov}]}}", "{refine: true, quiet: true}"
    step = f"- {{id: est, command: estimate, inputs: {inputs}, outputs: {{output: motion.json}}, args: {args}}}"
    wf = write_steps(d, step, name="est.yaml")
    main(["estimate", str(ref), str(mov), "-o", str(d / "warm.json"), "--refine", "-q"])
    t0 = time.perf_counter()
    main(["estimate", str(ref), str(mov), "-o", str(d / "direct.json"), "--refine", "-q"])
    direct = time.perf_counter() - t0
    wf_t = _run(wf, d / "est_out", LocalExecutor(1, preload=("gcomreg.cli.main",)))
    return [
        ["estimate 24³ --refine, in-process main()", direct, ""],
        ["estimate 24³ --refine, as a workflow step (new pool)", wf_t, ""],
    ]


if __name__ == "__main__":
    print(run())
