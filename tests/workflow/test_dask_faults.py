"""Faults on Dask (issue 11): a time limit cancels the task, an interrupt cancels what runs.

A Dask worker cannot stop a task's thread; what the runner guarantees is that such a task
never writes into the output folder (it writes only into its staging folder, discarded).
"""

from __future__ import annotations

import time

import pytest

from gcomreg.cli.catalog import ClickCatalog
from gcomreg.cli.main import cli
from gcomreg.workflow import execute, load_workflow, plan_run
from gcomreg.workflow.runner import RunInterrupted, RunReporter
from tests.helpers.workflow import write_workflow

pytestmark = pytest.mark.xdist_group("dask")

WORKFLOW = """
schema: gcomreg-workflow/1
vars: {limit: 60.0}
steps:
  - {id: slow, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 3}, timeout: "${limit}",
     outputs: {out: slow.txt}}
  - {id: fine, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0}, outputs: {out: fine.txt}}
"""


def _plan(tmp_path, limit: float):
    from gcomreg.workflow.variables import Override

    wf = write_workflow(tmp_path, WORKFLOW)
    ov = Override(key="limit", value=limit, text=str(limit), origin="--set limit")
    return plan_run(load_workflow(wf), out_dir=tmp_path / "out", catalog=ClickCatalog(cli), overrides=[ov])


@pytest.mark.slow
def test_a_step_over_its_time_limit_is_cancelled_on_dask(tmp_path, dask_scheduler):
    from gcomreg.workflow.executors import DaskExecutor

    plan = _plan(tmp_path, 0.5)
    with DaskExecutor(dask_scheduler) as ex:
        (result,) = execute([plan], executor=ex)
    by = {s.step_id: s for s in result.steps}
    assert by["slow"].status == "failed" and "timed out after 0.5 s" in by["slow"].message
    assert by["fine"].status == "done"
    time.sleep(3.5)  # the cancelled task's thread has finished its sleep by now
    assert not (tmp_path / "out" / "slow.txt").exists(), "a cancelled task wrote into the output folder"


class _StopWhenStarted(RunReporter):
    def step_started(self, plan, step):
        if step.id == "slow":
            raise KeyboardInterrupt


@pytest.mark.slow
def test_an_interrupt_cancels_the_tasks_on_dask(tmp_path, dask_scheduler):
    from gcomreg.workflow.executors import DaskExecutor

    plan = _plan(tmp_path, 60)
    with pytest.raises(RunInterrupted) as info, DaskExecutor(dask_scheduler) as ex:
        execute([plan], executor=ex, reporter=_StopWhenStarted())
    (result,) = info.value.results
    assert {s.step_id: s.status for s in result.steps}["slow"] == "interrupted"
    time.sleep(3.5)
    assert not (tmp_path / "out" / "slow.txt").exists()
