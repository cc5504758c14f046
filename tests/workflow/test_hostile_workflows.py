"""Hostile and careless use of `gcomreg run` (issue 11): every class has a test here.

* the skip rule sees every byte a step reads: sidecars, label tables, Interfile data files,
  files deep inside folders, rewrites that restore size and mtime;
* a fault stays in its step: crashed workers, time limits, SIGTERM/SIGINT, a killed runner;
* a failed attempt keeps the previous good outputs; clean-up never touches other files;
* a workflow writes only inside --output; --dry-run imports nothing;
* subject ids that collide with the batch's own files are refused before anything runs.

Signal tests run `gcomreg run` in a subprocess with timeouts; no sleep is longer than 2 s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import click
import pytest

from gcomreg.cli.catalog import ClickCatalog, is_output_param
from gcomreg.cli.main import cli, main
from gcomreg.workflow.batch import read_subjects
from gcomreg.workflow.errors import WorkflowError
from tests.helpers.processes import alive, wait_for
from tests.helpers.workflow import provenance, run, statuses, write_pair, write_steps, write_workflow

HERE = Path(__file__).resolve().parents[2]  # the repository: tests.helpers is importable from it


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1
    assert err[-1].startswith("Error: "), err
    assert "internal error" not in err[-1]
    return err[-1]


# -- 2. the skip rule sees every byte a step depends on ------------------------------------

READER = """
schema: gcomreg-workflow/1
vars: {data: "", log: ""}
steps:
  - id: read
    python: tests.helpers.hostile_steps:copy_input
    inputs: {data: "${data}"}
    params: {log: "${log}"}
    outputs: {out: read.txt}
"""


@dataclass(frozen=True)
class Companion:
    """Files a step reads beside (or inside) its main input, and the one edit that must rerun it."""

    files: dict[str, str | bytes]  # path below the data folder → contents
    main: str  # what the step is given
    edit: tuple[str, str | bytes]  # path → new contents
    changed: str  # what the rerun's reason must name
    keep_mtime: bool = False  # restore the old mtime (to the nanosecond) after the edit


def _write(p: Path, data: str | bytes) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, bytes):
        p.write_bytes(data)
    else:
        p.write_text(data)


def _setup(d: Path, case: Companion) -> Path:
    for name, data in case.files.items():
        _write(d / name, data)
    return d / case.main


def _edit(d: Path, case: Companion) -> None:
    p = d / case.edit[0]
    st = p.stat()
    _write(p, case.edit[1])
    if case.keep_mtime:
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))


GEOMETRY = '{{"geometry": {{"angles_deg": [0, {}], "radius_mm": [250, 250]}}}}'
LABELS = '{{"labels": [{{"value": 9, "name": "{}"}}]}}'
DICOM = {f"ct/series1/IM{i:04d}": b"DICM" + bytes([i]) * 32 for i in range(3)}
INTERFILE_NAMED = "!INTERFILE :=\n!name of data file := voxels.bin\n"

# case: Companion(files written, what the step reads, (file edited, its new contents), what the reason names)
PROJECTION = Companion(
    {"proj.nii.gz": b"\x1f\x8b fake counts", "proj.json": GEOMETRY.format(3)},
    "proj.nii.gz",
    ("proj.json", GEOMETRY.format(4)),
    "proj.json",
)
COMPANION_CASES = {
    "projection sidecar": PROJECTION,
    "label table": Companion(
        {"labels.nii.gz": b"\x1f\x8b fake labels", "labels.json": LABELS.format("lv_wall")},
        "labels.nii.gz",
        ("labels.json", LABELS.format("rv_wall")),
        "labels.json",
    ),
    "interfile data file (same stem)": Companion(
        {"sino.h00": "!INTERFILE :=\n!matrix size [1] := 4\n", "sino.a00": b"\0" * 64},
        "sino.h00",
        ("sino.a00", b"\0" * 63 + b"\1"),
        "sino.a00",
    ),
    "interfile data file (named in the header)": Companion(
        {"img.hv": INTERFILE_NAMED, "voxels.bin": b"\0" * 64}, "img.hv", ("voxels.bin", b"\1" * 64), "voxels.bin"
    ),
    "file deep inside a DICOM folder": Companion(DICOM, "ct", ("ct/series1/IM0001", b"DICM" + bytes([9]) * 32), "ct"),
    "rewrite keeping size and mtime": Companion(  # the same size, and the old mtime to the nanosecond
        {"motion.json": '{"a": 1}'}, "motion.json", ("motion.json", '{"a": 2}'), "motion.json", keep_mtime=True
    ),
}


@pytest.mark.parametrize("case", list(COMPANION_CASES))
def test_editing_any_file_a_step_reads_runs_it_again(tmp_path, case):
    companion = COMPANION_CASES[case]
    data = tmp_path / "data"
    data.mkdir()
    main_file = _setup(data, companion)
    wf = write_workflow(tmp_path, READER)
    out, log = tmp_path / "out", tmp_path / "calls.txt"
    args = (wf, "--output", out, "--set", f"data={main_file}", "--set", f"log={log}")
    assert run(*args) == 0
    assert run(*args) == 0
    assert statuses(out) == {"read": "skipped"}, "unchanged inputs are up to date"
    _edit(data, companion)
    assert run(*args) == 0
    step = provenance(out)["steps"][0]
    assert step["status"] == "done", f"{case}: an edit must make the step run again"
    assert companion.changed in step["reason"]


def test_a_removed_sidecar_runs_the_step_again(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    proj = _setup(data, PROJECTION)
    wf = write_workflow(tmp_path, READER)
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--set", f"data={proj}") == 0
    (data / "proj.json").unlink()
    assert run(wf, "--output", out, "--set", f"data={proj}") == 0
    assert provenance(out)["steps"][0]["reason"] == "input removed: " + str(data / "proj.json")


def test_an_edited_sidecar_a_step_wrote_beside_its_output_runs_it_again(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: make, python: tests.helpers.hostile_steps:write_beside, outputs: {out: sim/p.nii.gz}}
      - {id: use, python: tests.helpers.hostile_steps:copy_input, inputs: {data: sim/p.nii.gz},
         outputs: {out: use.txt}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    assert (out / "sim" / "p.json").exists(), "the undeclared sidecar is moved into place too"
    assert run(wf, "--output", out) == 0
    assert statuses(out) == {"make": "skipped", "use": "skipped"}
    (out / "sim" / "p.json").write_text('{"sidecar": 2}\n')
    assert run(wf, "--output", out) == 0
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["make"]["status"] == "done" and "sim/p.json" in steps["make"]["reason"]


# -- 3. one fault stays in its own step ------------------------------------------------------


@pytest.mark.slow
def test_a_segfault_fails_only_its_step_and_is_retried_alone(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: crash, python: tests.helpers.hostile_steps:segfault_once, params: {marker: "${marker}"},
         outputs: {out: crash.txt}}
      - {id: slow, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 1.0},
         outputs: {out: slow.txt}}
      - {id: after, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0},
         inputs: {x: slow.txt}, outputs: {out: after.txt}}
    """,
        variables={"marker": ""},
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--jobs", "2", "--set", f"marker={tmp_path / 'm'}") == 0
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["crash"]["attempts"] == 2, "the crashed step is retried"
    assert steps["slow"]["attempts"] == 1, "a step running beside the crash keeps its attempt"
    assert steps["after"]["attempts"] == 1
    assert (out / "crash.txt").read_text() == "survived a segfault\n"
    assert steps["slow"]["worker"] != steps["crash"]["worker"]


@pytest.mark.slow
def test_a_worker_that_always_dies_says_how(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: die, python: tests.helpers.workflow:kill_always, outputs: {out: 1.txt}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 1
    step = provenance(out)["steps"][0]
    assert step["status"] == "failed" and step["attempts"] == 2
    assert "exited with status 17" in step["message"]


def test_a_step_over_its_timeout_fails_alone(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: hang, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 60},
         timeout: 0.5, outputs: {out: hang.txt}}
      - {id: fine, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0.2},
         outputs: {out: fine.txt}}
      - {id: blocked, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0},
         inputs: {x: hang.txt}, outputs: {out: b.txt}}
    """,
    )
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert run(wf, "--output", out, "--jobs", "2") == 1
    assert time.monotonic() - t0 < 20
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["hang"]["status"] == "failed" and "timed out after 0.5 s" in steps["hang"]["message"]
    assert steps["hang"]["attempts"] == 1, "a hang is not retried"
    assert steps["fine"]["status"] == "done"
    assert steps["blocked"]["status"] == "blocked"
    assert not (out / "hang.txt").exists()


@pytest.mark.slow
def test_step_timeout_on_the_command_line(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: hang, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 60},
         outputs: {out: hang.txt}}
      - {id: own, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 1.5}, timeout: 1m,
         outputs: {out: own.txt}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--step-timeout", "1s", "--jobs", "2") == 1
    assert statuses(out) == {"hang": "failed", "own": "done"}, "a step's own timeout wins"


@pytest.mark.parametrize("bad", ["0", "-3", "ten", "5 days"])
def test_bad_time_limits_are_clean_errors(capsys, tmp_path, bad):
    wf = write_steps(
        tmp_path,
        f"""
      - {{id: a, python: tests.helpers.workflow:write_text, params: {{text: x}}, timeout: "{bad}",
         outputs: {{out: a.txt}}}}
    """,
    )
    assert run(wf, "--output", tmp_path / "out") == 1
    assert "timeout" in _error_line(capsys)
    assert run(wf, "--output", tmp_path / "out", "--step-timeout", bad) == 2
    assert "--step-timeout" in _error_line(capsys)


SLOW = """
schema: gcomreg-workflow/1
vars: {pidfile: "", late: ""}
steps:
  - {id: quick, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0}, outputs: {out: q.txt}}
  - id: slow
    python: tests.helpers.hostile_steps:sleep_then_write
    params: {sleep: 2, pidfile: "${pidfile}", late: "${late}"}
    inputs: {q: q.txt}
    outputs: {out: slow.txt}
  - {id: later, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0},
     inputs: {s: slow.txt}, outputs: {out: later.txt}}
"""


def _popen_run(workflow: Path, *args: object) -> subprocess.Popen:
    """``gcomreg run WORKFLOW ARGS`` in a child process (tests/ on its path), its output piped."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    entry = "from gcomreg.cli.main import entry; entry()"
    return subprocess.Popen(
        [sys.executable, "-c", entry, "run", str(workflow), *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_signals,
    )


def _default_signals() -> None:
    """The child starts with the default signal dispositions: a suite started in the background
    (``cmd &``) inherits SIGINT ignored, which gcomreg keeps ignored on purpose (nohup's rule)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def _start_run(tmp_path: Path) -> tuple[subprocess.Popen, Path, Path, Path]:
    wf = write_workflow(tmp_path, SLOW)
    out, pidfile, late = tmp_path / "out", tmp_path / "worker.pid", tmp_path / "late.txt"
    proc = _popen_run(wf, "--output", out, "-q", "--set", f"pidfile={pidfile}", "--set", f"late={late}")
    assert wait_for(lambda: pidfile.exists() and pidfile.read_text().strip()), "the slow step started"
    return proc, out, pidfile, late


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
@pytest.mark.slow
def test_a_signal_ends_the_workers_records_the_run_and_exits_128_plus_n(tmp_path, sig, status):
    proc, out, pidfile, late = _start_run(tmp_path)
    worker = int(pidfile.read_text())
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == status, err
    assert err.strip().splitlines()[-1].startswith(f"Error: interrupted by {sig.name}")
    assert wait_for(lambda: not alive(worker), 5), "the worker was ended with the run"
    prov = provenance(out)
    assert prov["status"] == "interrupted"
    assert {s["id"]: s["status"] for s in prov["steps"]} == {
        "quick": "done",
        "slow": "interrupted",
        "later": "not run",
    }
    time.sleep(2.2)  # past the slow step's sleep: nothing may appear now
    assert not late.exists() and not (out / "slow.txt").exists()
    assert not list((out / ".gcomreg-run").glob("stage/*")), "the attempt's staging is removed"
    state = json.loads((out / ".gcomreg-run" / "state.json").read_text())
    assert set(state["steps"]) == {"quick"}, "an interrupted step is not recorded as done"


@pytest.mark.slow
def test_a_killed_runner_takes_its_workers_with_it(tmp_path):
    if not sys.platform.startswith("linux"):
        pytest.skip("parent-death signal is Linux only")
    proc, out, pidfile, late = _start_run(tmp_path)
    worker = int(pidfile.read_text())
    proc.kill()  # kill -9: no handler runs
    proc.communicate(timeout=10)
    assert wait_for(lambda: not alive(worker), 10), "the worker outlived a killed runner"
    time.sleep(2.2)
    assert not late.exists() and not (out / "slow.txt").exists()


@pytest.mark.slow
def test_a_failed_attempt_keeps_the_previous_good_outputs(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: make, python: tests.helpers.hostile_steps:write_then_maybe_fail,
         params: {text: "${text}", fail: "${fail}"}, outputs: {a: a.txt, b: sub/b.txt}}
      - {id: use, python: tests.helpers.workflow:concat, inputs: {parts: [a.txt]}, outputs: {out: c.txt}}
    """,
        variables={"text": "v1", "fail": False},
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    assert run(wf, "--output", out, "--set", "text=v2", "--set", "fail=true") == 1
    assert statuses(out) == {"make": "failed", "use": "blocked"}
    assert (out / "a.txt").read_text() == "v1\n", "the good output of the last attempt stays"
    assert (out / "sub" / "b.txt").read_text() == "v1\n"
    assert run(wf, "--output", out) == 0  # the failure is remembered: it runs again
    assert statuses(out)["make"] == "done"


@pytest.mark.slow
def test_clean_up_never_touches_files_the_step_did_not_write(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: a}}
      - {id: ab, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 0}, outputs: {out: a.b}}
    """,
    )
    out = tmp_path / "out"
    out.mkdir()
    keep = [out / ".a.b.123.tmp.b", out / ".a.xyz.tmp", out / "notes.txt"]
    for k in keep:
        k.write_text("not the runner's\n")
    assert run(wf, "--output", out) == 0
    assert run(wf, "--output", out, "--force") == 0
    for k in keep:
        assert k.read_text() == "not the runner's\n", k


@pytest.mark.slow
def test_a_folder_the_workflow_did_not_write_is_never_replaced(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - id: phantom
        command: simulate phantom
        outputs: {output: ph}
        args: {name: mcat, size: 16, quiet: true}
    """,
    )
    out = tmp_path / "out"
    (out / "ph").mkdir(parents=True)
    (out / "ph" / "clinical.dcm").write_bytes(b"precious")
    assert run(wf, "--output", out) == 1
    assert "did not write" in provenance(out)["steps"][0]["message"]
    assert (out / "ph" / "clinical.dcm").read_bytes() == b"precious"
    (out / "ph" / "clinical.dcm").unlink()
    assert run(wf, "--output", out) == 0, "an empty folder may be filled"
    assert (out / "ph" / "activity.nii.gz").exists()
    assert run(wf, "--output", out, "--force") == 0, "its own earlier output is replaced"


# -- 5. a workflow writes only inside --output -------------------------------------------------


def _plan_error(capsys, tmp_path, steps: str) -> str:
    wf = write_steps(tmp_path, steps)
    assert run(wf, "--output", tmp_path / "out", "--dry-run") == 1
    return _error_line(capsys)


def test_an_output_parameter_under_inputs_is_refused(capsys, tmp_path):
    target = tmp_path / "precious.json"
    target.write_text("{}")
    (tmp_path / "r.nii.gz").write_bytes(b"x")
    step = f"{{id: est, command: estimate, inputs: {{reference: r.nii.gz, moving: [r.nii.gz], output: {target}}}}}"
    line = _plan_error(capsys, tmp_path, "- " + step)
    assert "'output' is a file 'gcomreg estimate' writes; declare it under outputs" in line
    assert target.read_text() == "{}"


@pytest.mark.parametrize(
    "token",
    ["/tmp/gcomreg-escape.json", "relative.json", "--output=/tmp/gcomreg-escape.json", "-o/tmp/x.json"],
)
def test_raw_args_may_write_only_declared_outputs(capsys, tmp_path, token):
    (tmp_path / "r.nii.gz").write_bytes(b"x")
    tokens = ["${inputs.ref}", "${inputs.ref}", "-q"] + (["-o", token] if not token.startswith("-") else [token])
    args = json.dumps(tokens)
    step = f"{{id: est, command: estimate, inputs: {{ref: r.nii.gz}}, outputs: {{motion: m.json}}, args: {args}}}"
    line = _plan_error(capsys, tmp_path, "- " + step)
    assert "is not a declared output" in line


@pytest.mark.slow
def test_raw_args_with_declared_outputs_are_staged_in_every_spelling(tmp_path):
    ref, mov, _ = write_pair(tmp_path / "data", size=16)
    wf = write_steps(
        tmp_path,
        f"""
      - id: est
        command: estimate
        inputs: {{ref: {ref}, mov: {mov}}}
        outputs: {{motion: m.json, tfm: t.tfm}}
        args: ["${{inputs.ref}}", "${{inputs.mov}}", "--output=${{outputs.motion}}",
               "--itk-out", "${{outputs.tfm}}", --method, pa, -q]
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    assert json.loads((out / "m.json").read_text())["schema"] == "gcomreg-motion/1"
    assert (out / "t.tfm").read_text().startswith("#Insight Transform File")


def test_an_output_through_a_symbolic_link_out_of_the_folder_is_refused(capsys, tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "link").symlink_to(outside)
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: link/a.txt}}
    """,
    )
    assert run(wf, "--output", out) == 1
    assert "symbolic link" in _error_line(capsys)
    assert not list(outside.iterdir())


def test_every_file_parameter_of_every_command_is_classified():
    """A parameter that writes must be known as an output (or a workflow could write anywhere)."""
    catalog = ClickCatalog(cli)
    written, read = set(), set()
    for name in catalog.names():
        for p in catalog._command(name).params:
            if isinstance(p.type, click.Path | click.File):
                (written if is_output_param(p) else read).add(f"{name}:{p.name}")
    for must in (
        "estimate:output",
        "estimate:itk_out",
        "compare images:csv_path",
        "compare motion:json_path",
        "compare polar:segments_csv",
        "simulate phantom:output",
        "simulate acquisition:schedule_out",
        "convert:output",
    ):
        assert must in written, must
    for must in (
        "estimate:reference",
        "estimate:moving",
        "sum:like",
        "reconstruct:mu_path",
        "convert:input_path",
        "recon-mc:schedule_path",
        "compare motion:truth",
    ):
        assert must in read, must
    for item in read:  # a name that reads like an output must be classified as one
        pname = item.split(":")[1]
        assert not (pname.startswith("out") or pname.endswith("_out")), item


MARKER_MODULE = """
from pathlib import Path
Path(__file__).with_name("imported.txt").write_text("the module ran\\n")

def step(ctx):
    for p in ctx.outputs.values():
        p.write_text("ran\\n")
"""


def test_dry_run_and_planning_import_nothing(tmp_path, capsys):
    (tmp_path / "side_effect_mod_h11.py").write_text(MARKER_MODULE)
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: side_effect_mod_h11:step, outputs: {out: a.txt}}
    """,
    )
    assert run(wf, "--output", tmp_path / "out", "--dry-run") == 0
    assert "side_effect_mod_h11" not in sys.modules
    assert not (tmp_path / "imported.txt").exists(), "--dry-run ran the workflow's code"
    assert run(wf, "--output", tmp_path / "out") == 0  # the worker imports it, the runner does not
    assert "side_effect_mod_h11" not in sys.modules
    assert (tmp_path / "out" / "a.txt").read_text() == "ran\n"
    (tmp_path / "imported.txt").unlink()
    bad = write_workflow(
        tmp_path,
        """
    schema: gcomreg-workflow/1
    steps:
      - {id: a, python: side_effect_mod_h11:nope, outputs: {out: a.txt}}
    """,
        name="bad.yaml",
    )
    assert run(bad, "--output", tmp_path / "out2", "--dry-run") == 1
    assert "has no function 'nope'" in _error_line(capsys)
    assert not (tmp_path / "imported.txt").exists()


# -- 4/7. hostile workflow files and subjects files -------------------------------------------


def _bomb(levels: int = 9) -> str:
    lines = ["schema: gcomreg-workflow/1", "vars:", "  l0: &l0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, levels):
        refs = ", ".join([f"*l{i - 1}"] * 10)
        lines.append(f"  l{i}: &l{i} [{refs}]")
    lines += ["steps:", f"  - {{id: a, python: tests.helpers.workflow:write_text, params: {{t: *l{levels - 1}}}}}"]
    return "\n".join(lines) + "\n"


HOSTILE_YAML = {
    "self-referencing anchor (list)": (
        "schema: gcomreg-workflow/1\nvars: &v {a: *v}\nsteps: []\n",
        "refers to the anchor",
    ),
    "self-referencing anchor (merge)": (
        "schema: gcomreg-workflow/1\nvars: &v {<<: *v}\nsteps: []\n",
        "refers to the anchor",
    ),
    "alias expansion bomb": (_bomb(), "expansion bomb"),
    "deep nesting": ("schema: gcomreg-workflow/1\nvars: {a: " + "[" * 5000 + "]" * 5000 + "}\n", "nest"),
    "python tag": ("schema: gcomreg-workflow/1\nvars: {a: !!python/object/apply:os.system [ls]}\n", "not supported"),
    "bad int tag": ("schema: gcomreg-workflow/1\nvars: {a: !!int twelve}\n", "not a valid int"),
    # PyYAML's int constructor indexes the text: an empty one raised IndexError (found by the fuzz test)
    "empty int tag": ("schema: gcomreg-workflow/1\nvars: {a: !!int , b: 1}\n", "not a valid int"),
    "empty int key": ("schema: gcomreg-workflow/1\nvars: {!!int : 1}\n", "not a valid int"),
    "complex key": ("schema: gcomreg-workflow/1\n? [a, b]\n: 1\n", "key must be a plain value"),
    "binary junk": ("schema: \x00\x01\x02", "not valid YAML"),
    "variable doubling bomb": (
        "schema: gcomreg-workflow/1\nvars:\n  v0: x\n"
        + "".join(f'  v{i}: "${{v{i - 1}}}${{v{i - 1}}}"\n' for i in range(1, 40))
        + 'steps:\n  - {id: a, python: tests.helpers.workflow:write_text, params: {t: "${v39}"}, outputs: {o: a}}\n',
        "grows beyond",
    ),
    "matrix explosion": (
        "schema: gcomreg-workflow/1\nsteps:\n  - id: a\n    python: tests.helpers.workflow:write_text\n"
        "    matrix: {" + ", ".join(f"k{i}: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]" for i in range(9)) + "}\n"
        "    outputs: {o: a.txt}\n",
        "at most",
    ),
}


@pytest.mark.parametrize("case", list(HOSTILE_YAML))
@pytest.mark.slow
def test_hostile_workflow_files_are_clean_errors_quickly(capsys, tmp_path, case):
    text, fragment = HOSTILE_YAML[case]
    wf = tmp_path / "wf.yaml"
    wf.write_text(text, encoding="utf-8", errors="surrogateescape")
    t0 = time.monotonic()
    assert run(wf, "--output", tmp_path / "out", "--dry-run") == 1
    assert time.monotonic() - t0 < 10
    assert fragment in _error_line(capsys)


HOSTILE_CSV = {
    "NUL bytes": (b"subject,text\ns1,a\x00b\n", "NUL"),
    "huge field": (b"subject,text\ns1," + b"x" * 200_000 + b"\n", "not a valid CSV"),
    "unterminated quote": (b'subject,text\ns1,"abc\n', None),
    "not UTF-8": (b"subject,text\ns1,\xff\xfe\n", "cannot read"),
    "ids differing in case": (b"subject,text\nS01,a\ns01,b\n", "case differs"),
    "subject named like the summary": (b"subject,text\nsummary.csv,a\n", "writes its own"),
    "subject named like batch.json": (b"subject,text\nBATCH.JSON,a\n", "writes its own"),
    "path traversal": (b"subject,text\n../up,a\n", "use letters"),
    "extra cells": (b"subject,text\ns1,a,b\n", "more cells"),
    "header only": (b"subject,text\n", "no subjects"),
}


@pytest.mark.parametrize("case", list(HOSTILE_CSV))
def test_hostile_subjects_files_are_clean_errors(tmp_path, case):
    data, fragment = HOSTILE_CSV[case]
    path = tmp_path / "subjects.csv"
    path.write_bytes(data)
    try:
        read_subjects(path)
    except WorkflowError as exc:
        assert fragment is None or fragment in str(exc), str(exc)
    else:
        assert fragment is None, "expected a clean error"


BATCH = """
schema: gcomreg-workflow/1
vars: {text: x}
steps:
  - {id: a, python: tests.helpers.workflow:write_text, params: {text: "${text}"}, outputs: {out: a.txt}}
"""


def test_subject_folders_that_collide_are_refused_before_anything_runs(capsys, tmp_path):
    wf = write_workflow(tmp_path / "s1", BATCH)  # the workflow lives where subject s1 would write
    csv_path = tmp_path / "subjects.csv"
    csv_path.write_text("subject,text\ns1,a\ns2,b\n")
    assert run(wf, "--subjects", csv_path, "--output", tmp_path) == 1
    assert "holds the workflow file" in _error_line(capsys)
    assert not (tmp_path / "s2").exists(), "nothing ran"
    out = tmp_path / "cohort"
    out.mkdir()
    (out / "s2").write_text("a file where the subject's folder would be\n")
    wf2 = write_workflow(tmp_path, BATCH, name="wf2.yaml")
    assert run(wf2, "--subjects", csv_path, "--output", out) == 1
    assert "exists and is not a folder" in _error_line(capsys)
    assert not (out / "s1").exists()


def test_a_subject_reading_another_subjects_output_is_refused(capsys, tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.workflow:concat, inputs: {parts: ["${src}"]}, outputs: {out: a.txt}}
    """,
        variables={"src": ""},
    )
    out = tmp_path / "out"
    (out / "s1").mkdir(parents=True)
    (out / "s1" / "a.txt").write_text("s1's earlier output\n")
    (tmp_path / "in.txt").write_text("input\n")
    csv_path = tmp_path / "subjects.csv"
    csv_path.write_text(f"subject,src\ns1,{tmp_path / 'in.txt'}\ns2,{out / 's1' / 'a.txt'}\n")
    assert run(wf, "--subjects", csv_path, "--output", out) == 1
    assert "which subject s1's run would write" in _error_line(capsys)


@pytest.mark.slow
def test_sigterm_during_a_batch_still_writes_the_summary(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: slow, python: tests.helpers.hostile_steps:sleep_then_write, params: {sleep: 2, pidfile: "${pidfile}"},
         outputs: {out: slow.txt}}
    """,
        variables={"pidfile": ""},
    )
    pidfile = tmp_path / "worker.pid"
    csv_path = tmp_path / "subjects.csv"
    csv_path.write_text(f"subject,pidfile\ns1,{pidfile}\ns2,{pidfile}\n")
    out = tmp_path / "out"
    proc = _popen_run(wf, "--subjects", csv_path, "--output", out, "-q")
    assert wait_for(lambda: pidfile.exists() and pidfile.read_text().strip())
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 143, err
    summary = (out / "summary.csv").read_text()
    assert "s1,interrupted" in summary and "s2,interrupted" in summary


@pytest.mark.slow
def test_an_edited_projection_sidecar_reconstructs_again_with_the_new_geometry(tmp_path):
    """The issue's own example: `reconstruct` must not stay "up to date" with a stale image."""
    data = tmp_path / "data"
    assert main(["simulate", "phantom", "mcat", "--size", "16", "-o", str(data / "ph"), "-q"]) == 0
    assert (
        main(
            [
                "simulate",
                "project",
                str(data / "ph" / "activity.nii.gz"),
                "--mu",
                str(data / "ph" / "mu.nii.gz"),
                "--views",
                "8",
                "--counts-total",
                "100000",
                "--noise-free",
                "-o",
                str(data / "p.nii.gz"),
                "-q",
            ]
        )
        == 0
    )
    wf = write_steps(
        tmp_path,
        """
      - id: recon
        command: reconstruct
        inputs: {projections: data/p.nii.gz}
        outputs: {output: img.nii.gz}
        args: {iterations: 1, subsets: 1, quiet: true}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    assert run(wf, "--output", out) == 0 and statuses(out) == {"recon": "skipped"}
    first = (out / "img.nii.gz").read_bytes()
    sidecar = data / "p.json"
    side = json.loads(sidecar.read_text())
    side["geometry"]["radius_mm"] = [r + 100.0 for r in side["geometry"]["radius_mm"]]
    sidecar.write_text(json.dumps(side, indent=2) + "\n")
    assert run(wf, "--output", out) == 0
    step = provenance(out)["steps"][0]
    assert step["status"] == "done" and step["reason"] == f"input changed: {sidecar}"
    assert (out / "img.nii.gz").read_bytes() != first, "the new geometry gives a new image"


def test_what_a_crashed_attempt_wrote_is_not_moved_into_place(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.hostile_steps:litter_then_die_once, params: {marker: "${marker}"},
         outputs: {out: a.txt}}
    """,
        variables={"marker": ""},
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out, "--set", f"marker={tmp_path / 'm'}") == 0
    assert provenance(out)["steps"][0]["attempts"] == 2
    assert (out / "a.txt").read_text() == "second attempt\n"
    assert not (out / "stray.txt").exists()


@pytest.mark.slow
def test_a_dicom_folder_a_step_wrote_can_be_replaced_by_gcomreg_later(tmp_path):
    """Its ownership marker names where it ended up, not the staging folder it was written in."""
    ref, _, _ = write_pair(tmp_path / "data", size=16)
    wf = write_steps(
        tmp_path,
        f"""
      - {{id: dcm, command: convert, inputs: {{input_path: {ref}}}, outputs: {{output: ct}},
         args: {{format: dicom, quiet: true}}}}
    """,
    )
    out = tmp_path / "out"
    assert run(wf, "--output", out) == 0
    marker = json.loads((out / "ct" / ".gcomreg-output.json").read_text())
    assert marker["path"] == str(out / "ct")
    assert run(wf, "--output", out) == 0 and statuses(out) == {"dcm": "skipped"}
    assert main(["convert", str(ref), str(out / "ct"), "--format", "dicom", "-q"]) == 0
