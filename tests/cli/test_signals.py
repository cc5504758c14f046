"""Signals (issue 25, item 7): SIGINT, SIGTERM and SIGHUP end a command cleanly.

What ``timeout``, SLURM, ``docker stop`` (SIGTERM), a closed terminal (SIGHUP) and Ctrl-C
(SIGINT) do to a running command: the outputs in progress are removed (the hidden temporary
files of ``reconstruct --save-every`` and the ``.NAME.<token>.tmp/`` folder of PET DICOM output),
one ``Error:`` line is printed and the exit status is 128 + the signal number (130, 143, 129).
In a workflow: the runner ends its workers on each of the three; a worker sent a signal itself
ends its step the same way (its temporaries removed, the step failed with the signal named) and
exits. Every test runs a real process and sends it a real signal, at a moment when an output is
known to be half written; no sleep is longer than the poll interval.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from gcomreg._helpers import HANDLED, Interrupted, SignalHandlers, critical
from gcomreg.cli.main import main
from gcomreg.io.images import write_image
from gcomreg.volume import Volume
from tests.helpers.workflow import provenance, write_workflow

HERE = Path(__file__).resolve().parents[2]  # the repository: tests.helpers is importable from it
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
#: The child starts with the dispositions of a fresh terminal, whatever this test process has
#: (under ``nohup`` SIGHUP is ignored, and an ignored signal is inherited and respected).
FRESH = (
    "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "signal.signal(signal.SIGTERM, signal.SIG_DFL); signal.signal(signal.SIGHUP, signal.SIG_DFL); "
)


def _popen(code: str, *args: object, cwd: Path | None = None) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen(
        [sys.executable, "-c", FRESH + code, *map(str, args)],
        env=env,
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _gcomreg(*args: object) -> subprocess.Popen[str]:
    return _popen("from gcomreg.cli.main import entry; entry()", *args)


def _wait_for(pred: Callable[[], bool], timeout: float = 30.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] not in ("Z", "X")
    except OSError:
        return True


def _stop(proc: subprocess.Popen[str], sig: int) -> tuple[int, list[str]]:
    """Send ``sig``; the exit status and the stderr lines starting with ``Error:``."""
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, [line for line in err.splitlines() if line.startswith("Error:")]


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*"))


@pytest.fixture(scope="module")
def acquisition(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("acq")
    args = ["simulate", "acquisition", "mcat", "--position", "1", "--size", "32", "--views", "30"]
    assert main([*args, "--voxel-subsamples", "1", "--seed", "1", "-o", str(d / "p.nii.gz"), "-q"]) == 0
    return d / "p.nii.gz"


# ----------------------------------------------------------------------------- a long command
@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_reconstruct_save_every_stopped_by_a_signal_leaves_nothing(acquisition, tmp_path, sig):
    """The issue's case: SIGTERM exited 143 with no Error line and left hidden ….tmp.nii.gz files;
    SIGINT cleaned up but exited 1 ("Error: aborted")."""
    out = tmp_path / "out"
    out.mkdir()
    proc = _gcomreg(
        "reconstruct", acquisition, "-o", out / "r.nii.gz", "--save-every", "1", "--iterations", "2000", "-q"
    )
    # wait until iterations are being written: their temporaries are staged in the folder
    assert _wait_for(lambda: len(_hidden(out)) >= 2), "the reconstruction did not start writing"
    status, errors = _stop(proc, sig)
    assert status == 128 + sig, errors
    assert errors == [f"Error: interrupted by {sig.name}; the outputs in progress were removed"]
    assert list(out.iterdir()) == [], "no output and no temporary is left"


@pytest.mark.slow
def test_pet_dicom_output_stopped_by_sigterm_leaves_no_temporary_folder(tmp_path):
    """The issue's case: PET DICOM output left a `.pet.<token>.tmp/` folder. The writer is slowed
    (0.2 s per slice) so that the signal arrives while the folder is half written."""
    vol = Volume(np.random.default_rng(0).random((16, 16, 40)).astype(np.float32) * 100, np.eye(4))
    write_image(tmp_path / "pet.nii.gz", vol)
    started = tmp_path / "started"
    slow = (
        "import time, pathlib, sys; import gcomreg.io.dicom.writing as w; save = w.save_dataset\n"
        "started = pathlib.Path(sys.argv[1])\n"
        "def slow(ds, path):\n"
        "    save(ds, path); started.touch(); time.sleep(0.2)\n"
        "w.save_dataset = slow; sys.argv = ['gcomreg', *sys.argv[2:]]\n"
        "from gcomreg.cli.main import entry; entry()"
    )
    proc = _popen(slow, started, "convert", tmp_path / "pet.nii.gz", tmp_path / "pet", "--modality", "PT")
    assert _wait_for(started.exists), "the PET writer did not start"
    assert [p.name for p in tmp_path.glob(".pet.*.tmp")], "the temporary folder exists while writing"
    status, errors = _stop(proc, signal.SIGTERM)
    assert status == 143 and errors == ["Error: interrupted by SIGTERM; the outputs in progress were removed"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pet.nii.gz", "started"], "no folder, no temporary"


@pytest.mark.slow
def test_a_signal_while_the_outputs_are_renamed_waits_for_the_renames(tmp_path):
    """Inside a transaction's commit (a critical section) a signal is held back: all outputs are
    in place, none half-renamed and no backup left, and only then does the command stop."""
    code = (
        "import os, signal, sys, pathlib; from gcomreg.io import atomic; from gcomreg._helpers import SignalHandlers\n"
        "h = SignalHandlers().install(); d = pathlib.Path(sys.argv[1]); real = atomic._commit_one\n"
        "def commit_one(s):\n"
        "    b = real(s); os.kill(os.getpid(), signal.SIGTERM); return b\n"
        "atomic._commit_one = commit_one\n"
        "try:\n"
        "    with atomic.output_transaction([d / 'a.txt', d / 'b.txt']):\n"
        "        atomic.atomic_write_text(d / 'a.txt', 'a'); atomic.atomic_write_text(d / 'b.txt', 'b')\n"
        "except KeyboardInterrupt as exc:\n"
        "    print('interrupted after', sorted(p.name for p in d.iterdir())); sys.exit(exc.exit_status)\n"
    )
    (tmp_path / "a.txt").write_text("old a")
    proc = _popen(code, tmp_path)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "interrupted after ['a.txt', 'b.txt']" in out
    assert (tmp_path / "a.txt").read_text() == "a" and (tmp_path / "b.txt").read_text() == "b"


# ----------------------------------------------------------------------------- in-process rules
def test_handlers_respect_ignored_signals_and_give_back_the_old_ones():
    old = {s: signal.getsignal(s) for s in HANDLED}
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        h = SignalHandlers().install()
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN, "an ignored signal stays ignored"
        assert signal.getsignal(signal.SIGTERM) == h._handler
        inner = SignalHandlers().install()  # an inner gcomreg set (the runner's inside the CLI's)
        assert signal.getsignal(signal.SIGTERM) == inner._handler
        inner.restore()
        assert signal.getsignal(signal.SIGTERM) == h._handler
        h.restore()
        assert signal.getsignal(signal.SIGTERM) == old[signal.SIGTERM]
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def test_a_signal_inside_a_critical_section_is_raised_when_it_ends_and_only_once():
    h = SignalHandlers().install()
    try:
        reached = []
        with pytest.raises(Interrupted) as exc:
            with critical():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)  # the handler runs here, and waits
                reached.append("end of the section")
                os.kill(os.getpid(), signal.SIGTERM)  # a second signal: ignored
                time.sleep(0.01)
        assert reached and exc.value.signum == signal.SIGTERM and exc.value.exit_status == 143
        os.kill(os.getpid(), signal.SIGHUP)  # after the first: ignored, not raised
        time.sleep(0.01)
    finally:
        h.restore()


def test_in_process_main_gives_back_the_handlers(capsys):
    before = {s: signal.getsignal(s) for s in HANDLED}
    assert main(["--version"]) == 0
    assert {s: signal.getsignal(s) for s in HANDLED} == before


# ----------------------------------------------------------------------------- the workflow
SLOW_STEP = """
schema: gcomreg-workflow/1
vars: {pidfile: "", side: "", started: ""}
steps:
  - id: slow
    python: tests.helpers.signal_steps:write_slowly
    params: {sleep: 60, pidfile: "${pidfile}", side: "${side}", started: "${started}"}
    outputs: {out: slow.txt}
  - id: after
    python: tests.helpers.signal_steps:write_slowly
    params: {sleep: 0, pidfile: "${pidfile}.after", side: "${side}", started: "${started}.after"}
    inputs: {s: slow.txt}
    outputs: {out: after.txt}
"""


def _start_slow_run(tmp_path: Path) -> tuple[subprocess.Popen[str], Path, int, Path]:
    wf = write_workflow(tmp_path, SLOW_STEP)
    out, side, started, pidfile = tmp_path / "out", tmp_path / "side", tmp_path / "started", tmp_path / "pid"
    side.mkdir()
    proc = _gcomreg(
        "run",
        wf,
        "--output",
        out,
        "-q",
        "--set",
        f"pidfile={pidfile}",
        "--set",
        f"side={side}",
        "--set",
        f"started={started}",
    )
    assert _wait_for(started.exists), "the slow step did not start"
    return proc, out, int(pidfile.read_text()), side


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_the_runner_stopped_by_each_signal_ends_its_workers(tmp_path, sig):
    proc, out, worker, _ = _start_slow_run(tmp_path)
    status, errors = _stop(proc, sig)
    assert status == 128 + sig and len(errors) == 1 and errors[0].startswith(f"Error: interrupted by {sig.name}")
    assert _wait_for(lambda: not _alive(worker), 10), "the worker was ended with the run"
    assert {s["id"]: s["status"] for s in provenance(out)["steps"]} == {"slow": "interrupted", "after": "not run"}
    assert not list((out / ".gcomreg-run").glob("stage/*")) and not (out / "slow.txt").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_worker_sent_a_signal_ends_its_step_cleanly_and_exits(tmp_path, sig):
    """SIGTERM or SIGHUP to a worker itself (``kill PID``; a scheduler signalling each process):
    the step's temporary (here one beside a file outside the output folder) is removed, the step
    fails naming the signal with status 128 + n in its log, the worker exits, the run ends with
    the step failed and the steps after it blocked."""
    proc, out, worker, side = _start_slow_run(tmp_path)
    assert [p.name for p in side.iterdir() if p.name.startswith(".side.txt.")], "half written"
    os.kill(worker, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    steps = {s["id"]: s for s in provenance(out)["steps"]}
    assert steps["slow"]["status"] == "failed" and steps["after"]["status"] == "blocked"
    log = (out / ".gcomreg-run" / "logs" / "slow.log").read_text()
    assert f"exit: {128 + sig} (interrupted by {sig.name})" in log, log
    assert list(side.iterdir()) == [], "the step's temporary was removed by the worker"
    assert _wait_for(lambda: not _alive(worker), 10), "the worker exited after its step"


@pytest.mark.slow
def test_a_command_step_whose_worker_is_sent_sigterm_ends_as_the_cli_does(acquisition, tmp_path):
    """A gcomreg command inside a worker: its own handlers (gcomreg._helpers) take over from the
    worker's, remove its outputs in progress and return 143, which the step reports."""
    wf = write_workflow(
        tmp_path,
        f"""
        schema: gcomreg-workflow/1
        steps:
          - id: recon
            command: reconstruct
            args: ["{acquisition}", "-o", "${{outputs.image}}", "--save-every", "1", "--iterations", "2000", "-q"]
            outputs: {{image: r.nii.gz}}
        """,
    )
    out = tmp_path / "out"
    proc = _gcomreg("run", wf, "--output", out, "-q")
    stage = out / ".gcomreg-run" / "stage"
    assert _wait_for(lambda: stage.exists() and len(_hidden(stage)) >= 2), "the step did not start writing"
    worker = _worker_of(proc.pid)
    os.kill(worker, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    log = (out / ".gcomreg-run" / "logs" / "recon.log").read_text()
    assert "exit: 143 (interrupted by SIGTERM; the outputs in progress were removed)" in log, log
    assert log.count("Error:") == 1
    assert not (out / "r.nii.gz").exists() and not list(stage.glob("*"))
    assert json.loads((out / "provenance.json").read_text())["status"] == "failed"


def _worker_of(runner: int) -> int:
    """The pid of the runner's step worker: a descendant that leads its own process group (the
    workers call setpgid; the fork server does not)."""
    parent, group = {}, {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        pid = int(stat.parent.name)
        parent[pid], group[pid] = int(fields[1]), int(fields[2])

    def below(pid: int) -> bool:
        while pid in parent and pid > 1:
            pid = parent[pid]
            if pid == runner:
                return True
        return False

    workers = [pid for pid in parent if group[pid] == pid and below(pid)]
    assert len(workers) == 1, workers
    return workers[0]
