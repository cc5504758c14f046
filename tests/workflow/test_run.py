"""Running workflows: order, skipping, resume, failure isolation, parallelism, provenance."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from gcomreg import __version__
from gcomreg.io.motionfile import read_motion_file
from gcomreg.metrics import motion_error
from gcomreg.motion import RigidMotion
from gcomreg.workflow.errors import WorkflowError
from gcomreg.workflow.state import lock_run_folder
from tests.helpers.workflow import calls, provenance, run, statuses, write_pair, write_steps, write_workflow

CHAIN = """
schema: gcomreg-workflow/1
name: chain
vars: {greeting: hello, suffix: "!", log: ""}
steps:
  - id: a
    python: tests.helpers.workflow:write_text
    params: {text: "${greeting}", log: "${log}"}
    outputs: {out: a.txt}
  - id: b
    python: tests.helpers.workflow:concat
    inputs: {parts: [a.txt, extra.txt]}
    params: {suffix: "${suffix}", log: "${log}"}
    outputs: {out: b.txt}
  - id: c
    python: tests.helpers.workflow:concat
    inputs: {parts: b.txt}
    params: {log: "${log}"}
    outputs: {out: c.txt}
  - id: side
    python: tests.helpers.workflow:write_text
    params: {text: independent, log: "${log}"}
    outputs: {out: side.txt}
"""


@pytest.fixture
def chain(tmp_path):
    (tmp_path / "extra.txt").write_text("extra\n")
    wf = write_workflow(tmp_path, CHAIN)
    log = tmp_path / "calls.txt"
    out = tmp_path / "out"
    return wf, out, log


def test_steps_run_in_dependency_order_and_a_second_run_is_a_no_op(chain):
    wf, out, log = chain
    assert run(wf, "--output", out, "--set", f"log={log}") == 0
    assert (out / "c.txt").read_text() == "hello\nextra\n!"
    prov = provenance(out)
    times = {s["id"]: (s["started"], s["ended"]) for s in prov["steps"]}
    assert times["a"][1] <= times["b"][0] and times["b"][1] <= times["c"][0]
    assert sorted(calls(log)) == ["a", "b", "c", "side"]
    assert run(wf, "--output", out, "--set", f"log={log}") == 0
    assert set(statuses(out).values()) == {"skipped"}
    assert len(calls(log)) == 4, "nothing may run the second time"


@pytest.mark.slow
def test_changing_an_input_reruns_only_its_dependents(chain):
    wf, out, log = chain
    assert run(wf, "--output", out, "--set", f"log={log}") == 0
    os.utime(wf.parent / "extra.txt")  # a new mtime, the same bytes: nothing changes
    assert run(wf, "--output", out, "--set", f"log={log}") == 0
    assert set(statuses(out).values()) == {"skipped"}
    (wf.parent / "extra.txt").write_text("changed\n")
    assert run(wf, "--output", out, "--set", f"log={log}") == 0
    assert statuses(out) == {"a": "skipped", "b": "done", "c": "done", "side": "skipped"}
    reasons = {s["id"]: s["reason"] for s in provenance(out)["steps"]}
    assert reasons["b"] == f"input changed: {wf.parent / 'extra.txt'}"
    assert (out / "c.txt").read_text() == "hello\nchanged\n!"


@pytest.mark.slow
def test_changing_a_parameter_reruns_that_step_and_what_its_output_changes(chain):
    wf, out, _ = chain
    assert run(wf, "--output", out) == 0
    assert run(wf, "--output", out, "--set", "suffix=?") == 0
    assert statuses(out) == {"a": "skipped", "b": "done", "c": "done", "side": "skipped"}
    reasons = {s["id"]: s["reason"] for s in provenance(out)["steps"]}
    assert reasons == {
        "a": "up to date",
        "b": "arguments changed",
        "c": "input changed: b.txt",
        "side": "up to date",
    }
    assert run(wf, "--output", out, "--set", "suffix=?", "--force") == 0
    assert set(statuses(out).values()) == {"done"}


@pytest.mark.slow
def test_a_deleted_or_edited_output_is_made_again(chain):
    wf, out, _ = chain
    assert run(wf, "--output", out) == 0
    (out / "a.txt").unlink()
    (out / "side.txt").write_text("tampered\n")
    assert run(wf, "--output", out) == 0
    # a's output is rebuilt byte-identical, so b and c stay skipped
    assert statuses(out) == {"a": "done", "b": "skipped", "c": "skipped", "side": "done"}
    assert (out / "side.txt").read_text() == "independent\n"


def test_editing_a_helper_module_reruns_its_steps(tmp_path):
    helper = tmp_path / "wf_local_helper_mod.py"
    helper.write_text(
        "from gcomreg.io.atomic import atomic_write_text\n"
        "def go(ctx):\n    atomic_write_text(ctx.outputs['out'], 'v1')\n"
    )
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: wf_local_helper_mod:go, outputs: {out: a.txt}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0 and (out / "a.txt").read_text() == "v1"
    assert run(wf, "--output", out) == 0 and statuses(out) == {"a": "skipped"}
    helper.write_text(helper.read_text() + "# edited\n")
    assert run(wf, "--output", out) == 0 and statuses(out) == {"a": "done"}


FAILING = """
schema: gcomreg-workflow/1
vars: {marker: ""}
steps:
  - {id: bad, python: tests.helpers.workflow:fail, outputs: {out: bad.txt}}
  - {id: after_bad, python: tests.helpers.workflow:concat, inputs: {parts: bad.txt},
     outputs: {out: ab.txt}}
  - {id: after_after, python: tests.helpers.workflow:concat, inputs: {parts: ab.txt},
     outputs: {out: aab.txt}}
  - {id: good, python: tests.helpers.workflow:write_text, params: {text: fine}, outputs: {out: good.txt}}
  - {id: after_good, python: tests.helpers.workflow:concat, inputs: {parts: good.txt},
     outputs: {out: ag.txt}}
"""


@pytest.mark.slow
def test_a_failure_blocks_only_its_dependents(capsys, tmp_path):
    wf = write_workflow(tmp_path, FAILING)
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 1
    err = capsys.readouterr().err
    assert "Error: 1 step(s) failed and 2 blocked; first: bad: deliberate failure" in err
    assert statuses(out) == {
        "bad": "failed",
        "after_bad": "blocked",
        "after_after": "blocked",
        "good": "done",
        "after_good": "done",
    }
    assert not (out / "bad.txt").exists(), "a failed step's outputs are removed"
    assert (out / "ag.txt").read_text() == "fine\n"
    log = (out / ".gcomreg-run" / "logs" / "bad.log").read_text()
    assert "deliberate failure" in log
    state = json.loads((out / ".gcomreg-run" / "state.json").read_text())
    assert state["steps"]["bad"]["status"] == "failed"
    assert run(wf, "--output", out) == 1  # a failed step is not marked done: it runs again
    assert statuses(out)["bad"] == "failed" and statuses(out)["good"] == "skipped"


def test_the_summary_table_lists_every_step(capsys, tmp_path):
    wf = write_workflow(tmp_path, FAILING)
    from gcomreg.cli.main import main

    assert main(["run", str(wf), "--output", str(tmp_path / "out")]) == 1
    text = capsys.readouterr().out
    for sid, status in (("bad", "failed"), ("after_bad", "blocked"), ("good", "done")):
        assert any(sid in ln and status in ln for ln in text.splitlines()), text
    assert "5 steps: 2 done, 0 skipped, 1 failed, 2 blocked" in text


@pytest.mark.slow
def test_an_interrupted_run_resumes_where_it_stopped(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: first, python: tests.helpers.workflow:write_text, params: {text: one, log: "${log}"},
         outputs: {out: 1.txt}}
      - id: flaky
        python: tests.helpers.workflow:fail_once
        params: {marker: "${marker}", log: "${log}"}
        inputs: {x: 1.txt}
        outputs: {out: 2.txt}
      - {id: last, python: tests.helpers.workflow:concat, inputs: {parts: [1.txt, 2.txt]},
         params: {log: "${log}"},
         outputs: {out: 3.txt}}
    """,
        variables={"marker": "", "log": ""},
    )
    out, log = tmp_path / "out", tmp_path / "calls.txt"
    sets = ("--set", f"marker={tmp_path / 'marker'}", "--set", f"log={log}")
    assert run(wf, "--output", out, *sets) == 1
    assert statuses(out) == {"first": "done", "flaky": "failed", "last": "blocked"}
    assert run(wf, "--output", out, *sets) == 0
    assert statuses(out) == {"first": "skipped", "flaky": "done", "last": "done"}
    assert calls(log) == ["first", "flaky", "flaky", "last"]
    assert (out / "3.txt").read_text() == "one\nsecond time lucky\n"


@pytest.mark.slow
def test_independent_steps_overlap_in_the_process_pool(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: s1, python: tests.helpers.workflow:write_text, params: {text: a, sleep: 0.6},
         outputs: {out: 1.txt}}
      - {id: s2, python: tests.helpers.workflow:write_text, params: {text: b, sleep: 0.6},
         outputs: {out: 2.txt}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--jobs", "2") == 0
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["s1"]["worker"] != steps["s2"]["worker"]
    assert steps["s1"]["started"] < steps["s2"]["ended"] and steps["s2"]["started"] < steps["s1"]["ended"]
    out1 = tmp_path / "out1"
    assert run(wf, "--output", out1, "--jobs", "1") == 0
    steps = {s["id"]: s for s in provenance(out1)["steps"]}
    assert steps["s1"]["ended"] <= steps["s2"]["started"], "--jobs 1 runs one step at a time"


@pytest.mark.slow
def test_a_killed_worker_is_retried_once(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: once, python: tests.helpers.workflow:kill_once, params: {marker: "${marker}"},
         outputs: {out: 1.txt}}
      - {id: always, python: tests.helpers.workflow:kill_always, outputs: {out: 2.txt}}
      - {id: fine, python: tests.helpers.workflow:write_text, params: {text: ok}, outputs: {out: 3.txt}}
    """,
        variables={"marker": ""},
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--set", f"marker={tmp_path / 'marker'}") == 1
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["once"]["status"] == "done" and steps["once"]["attempts"] == 2
    assert steps["always"]["status"] == "failed"
    assert "worker process died" in steps["always"]["message"]
    assert steps["fine"]["status"] == "done"
    assert (out / "1.txt").read_text() == "survived\n"


@pytest.mark.slow
def test_estimate_steps_run_the_cli_code_and_recover_the_motion(tmp_path):
    _, _, truth = write_pair(tmp_path / "data")
    wf = write_steps(
        tmp_path,
        """
      - id: est
        command: estimate
        inputs: {reference: data/ref.nii.gz, moving: [data/mov.nii.gz]}
        outputs: {output: motion.json, itk_out: mov.tfm}
        args: {method: "${method}", refine: true}
      - id: bad
        command: estimate
        inputs: {reference: data/ref.nii.gz, moving: [wf.yaml]}
        outputs: {output: bad.json}
    """,
        variables={"method": "gcom"},
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 1
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["est"]["status"] == "done" and steps["est"]["exit_code"] == 0
    assert steps["est"]["argv"][:3] == ["gcomreg", "estimate", "--output"]
    assert steps["bad"]["status"] == "failed" and steps["bad"]["exit_code"] == 1
    assert "unknown image format" in steps["bad"]["message"]
    assert not (out / "bad.json").exists()
    est = read_motion_file(out / "motion.json").frames[0].motion
    pts = np.array([[x, y, z] for x in (-20, 20) for y in (-20, 20) for z in (-20, 20)], float)
    err = motion_error(est, RigidMotion.from_matrix(truth), points_mm=pts, center_mm=np.zeros(3))
    assert err.rotation_error_deg < 0.5 and err.mean_displacement_error_mm < 0.5
    assert (out / "mov.tfm").read_text().startswith("#Insight Transform File")
    assert "Estimated motion" in (out / ".gcomreg-run" / "logs" / "est.log").read_text()
    assert run(wf, "--output", out, "--set", "method=gcom") == 1
    assert statuses(out) == {"est": "skipped", "bad": "failed"}


def test_provenance_records_code_environment_variables_and_steps(tmp_path):
    wf = write_workflow(
        tmp_path,
        """
    schema: gcomreg-workflow/1
    name: prov
    vars: {seed: 11, size: 64}
    profiles: {quick: {size: 8}, full: {}}
    steps:
      - id: a
        python: tests.helpers.workflow:write_text
        matrix: {k: [1, 2]}
        params: {text: "${k}", seed: "${seed}", noise_seed: 5}
        outputs: {out: "a${k}.txt"}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--set", "profile=quick", "--set", "seed=12") == 0
    prov = provenance(out)
    assert prov["schema"] == "gcomreg-provenance/1"
    assert prov["environment"]["gcomreg"]["version"] == __version__
    assert len(prov["environment"]["gcomreg"]["code_sha256"]) == 64
    for pkg in ("numpy", "scipy", "nibabel", "pydicom"):
        assert prov["environment"]["packages"][pkg]
    assert prov["environment"]["python"]["version"]
    assert prov["profile"] == "quick"
    assert prov["variables"] == {"seed": 12, "size": 8}
    assert prov["overrides"] == {"seed": 12}
    assert prov["seeds"] == {
        "a[k=1]": {"seed": 12, "noise_seed": 5},
        "a[k=2]": {"seed": 12, "noise_seed": 5},
    }
    assert prov["workflow"]["name"] == "prov" and len(prov["workflow"]["sha256"]) == 64
    step = prov["steps"][0]
    assert step["params"] == {"text": 1, "seed": 12, "noise_seed": 5}
    assert step["exit_code"] == 0 and step["status"] == "done" and step["seconds"] >= 0
    assert step["outputs"] == {"out": "a1.txt"} and step["matrix"] == {"k": 1}
    assert prov["started"] <= step["started"] <= step["ended"] <= prov["ended"]
    assert prov["counts"]["done"] == 2 and prov["status"] == "done"


def test_dry_run_prints_the_plan_and_writes_nothing(capsys, tmp_path):
    (tmp_path / "extra.txt").write_text("extra\n")
    wf = write_workflow(tmp_path, CHAIN)
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--dry-run") == 0
    text = capsys.readouterr().out
    assert not out.exists()
    assert "4 step(s) would run, 0 would be skipped." in text
    assert run(wf, "--output", out) == 0
    (tmp_path / "extra.txt").write_text("changed\n")
    capsys.readouterr()
    assert run(wf, "--output", out, "--dry-run") == 0
    text = capsys.readouterr().out
    assert "2 step(s) would run, 2 would be skipped." in text
    assert "after b runs" in text


def test_python_steps_receive_paths_params_and_the_matrix(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: w, python: tests.helpers.workflow:write_text, matrix: {n: [1, 2]}, params: {text: "${n}"},
         outputs: {out: "w/${n}.txt"}}
      - {id: d, python: tests.helpers.workflow:describe_context, inputs: {parts: "${w.out}"},
         params: {x: [1, {y: true}]}, outputs: {out: d.json}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    ctx = json.loads((out / "d.json").read_text())
    assert ctx["inputs"] == {"parts": [str(out / "w/1.txt"), str(out / "w/2.txt")]}
    assert ctx["input_matrix"] == {"parts": [{"n": 1}, {"n": 2}]}
    assert ctx["params"] == {"x": [1, {"y": True}]} and ctx["out_dir"] == str(out)


def test_two_runs_cannot_share_an_output_folder(tmp_path):
    state_dir = tmp_path / "out" / ".gcomreg-run"
    with lock_run_folder(state_dir):
        with pytest.raises(WorkflowError, match="another gcomreg run is using this output folder"):
            with lock_run_folder(state_dir):
                pass
    with lock_run_folder(state_dir):  # released
        pass


def test_default_output_folder_is_out_slash_name(tmp_path, monkeypatch):
    wf = write_workflow(
        tmp_path / "wfs",
        """
    schema: gcomreg-workflow/1
    name: demo
    steps:
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: a.txt}}
    """,
    )
    monkeypatch.chdir(tmp_path)
    assert run(wf) == 0
    assert Path(tmp_path / "out" / "demo" / "a.txt").read_text() == "x\n"
