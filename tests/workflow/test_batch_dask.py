"""Batches on Dask distributed: same results as the local pool, isolated failures, optional."""

from __future__ import annotations

import csv
import hashlib
import json
import sys

import pytest

from tests.helpers.workflow import provenance, run, statuses, write_pair, write_steps, write_workflow

pytestmark = pytest.mark.xdist_group("dask")

WORKFLOW = """
schema: gcomreg-workflow/1
name: dbatch
vars: {reference: "", moving: "", label: "", fail: false}
summary:
  rotation_deg: "est/motion.json:/frames/0/rotation_angle_deg"
  length: result.json:/length
steps:
  - id: est
    command: estimate
    inputs: {reference: "${reference}", moving: ["${moving}"]}
    outputs: {output: est/motion.json}
    args: {method: gcom, quiet: true}
  - id: note
    python: tests.helpers.workflow:write_text
    params: {text: "${subject} ${label}"}
    outputs: {out: note.txt}
  - id: result
    python: tests.helpers.workflow:json_result
    inputs: {parts: [note.txt], motion: est/motion.json}
    params: {fail: "${fail}"}
    outputs: {out: result.json}
"""


@pytest.fixture(scope="module")
def subjects(tmp_path_factory):
    root = tmp_path_factory.mktemp("dask_batch")
    rows = [["subject", "reference", "moving", "label", "fail"]]
    for i, (rot, fail) in enumerate(((5.0, "false"), (9.0, "false"), (-7.0, "true")), start=1):
        ref, mov, _ = write_pair(root / f"data{i}", rotation_deg=(0.0, rot, 0.0))
        rows.append([f"s{i}", str(ref), str(mov), f"case {i}", fail])
    path = root / "subjects.csv"
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return write_workflow(root, WORKFLOW), path, root


def motion_matrix(path):
    return json.loads(path.read_text())["frames"][0]["matrix"]


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_dask_batch_matches_the_local_pool_and_isolates_a_failure(capsys, dask_scheduler, subjects):
    wf, csv_path, root = subjects
    local, remote = root / "local", root / "dask"
    assert run(wf, "--subjects", csv_path, "--output", local, "--jobs", "2") == 1
    capsys.readouterr()
    assert run(wf, "--subjects", csv_path, "--output", remote, "--scheduler", dask_scheduler) == 1
    assert "Error: 1 of 3 subjects did not finish (s3: failed)" in capsys.readouterr().err
    for sid in ("s1", "s2"):
        assert statuses(remote / sid) == {"est": "done", "note": "done", "result": "done"}
        assert motion_matrix(remote / sid / "est/motion.json") == motion_matrix(local / sid / "est/motion.json")
        for name in ("note.txt", "result.json"):
            assert digest(remote / sid / name) == digest(local / sid / name)
    assert statuses(remote / "s3") == {"est": "done", "note": "done", "result": "failed"}
    with (remote / "summary.csv").open() as f:
        rows = {r["subject"]: r for r in csv.DictReader(f)}
    with (local / "summary.csv").open() as f:
        local_rows = {r["subject"]: r for r in csv.DictReader(f)}
    for sid in ("s1", "s2", "s3"):
        assert rows[sid]["rotation_deg"] == local_rows[sid]["rotation_deg"] != ""
    assert abs(float(rows["s2"]["rotation_deg"]) - 9.0) < 0.5
    prov = provenance(remote / "s1")
    assert prov["executor"].startswith(f"Dask scheduler {dask_scheduler}")
    workers = {s["worker"] for s in prov["steps"]}
    assert all(w.count(":") == 1 for w in workers)
    # the re-run on Dask does only what failed
    assert run(wf, "--subjects", csv_path, "--output", remote, "--scheduler", dask_scheduler) == 1
    assert statuses(remote / "s1") == {"est": "skipped", "note": "skipped", "result": "skipped"}
    assert statuses(remote / "s3") == {"est": "skipped", "note": "skipped", "result": "failed"}


@pytest.mark.slow
def test_dask_address_forms(dask_scheduler, subjects, tmp_path):
    wf, csv_path, _ = subjects
    host_port = dask_scheduler.removeprefix("tcp://")
    out = tmp_path / "out"
    assert run(wf, "--subjects", csv_path, "--output", out, "--scheduler", f"dask://{host_port}") == 1
    assert provenance(out / "s1")["status"] == "done"
    assert provenance(out / "s1")["executor"].startswith(f"Dask scheduler tcp://{host_port} (2 workers")


@pytest.mark.slow
def test_without_dask_the_runner_works_and_scheduler_says_what_to_install(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)  # 'import distributed' now fails
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: a.txt}}
    """,
    )
    assert run(wf, "--output", tmp_path / "out") == 0
    assert (tmp_path / "out" / "a.txt").read_text() == "x\n"
    assert run(wf, "--output", tmp_path / "out2", "--scheduler", "tcp://127.0.0.1:1") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['Error: --scheduler needs the optional dependency dask[distributed]: pip install "gcomreg[dask]"']
    assert not (tmp_path / "out2").exists()


@pytest.mark.slow
def test_an_unreachable_scheduler_is_one_error_line(capsys, monkeypatch, tmp_path):
    pytest.importorskip("distributed")
    wf = write_steps(
        tmp_path,
        """
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: a.txt}}
    """,
    )
    from gcomreg.workflow import executors

    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 1.0)
    assert run(wf, "--output", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9") == 1
    assert capsys.readouterr().err.startswith("Error: cannot connect to the Dask scheduler")


@pytest.mark.slow
def test_a_step_whose_dask_worker_dies_is_run_again(dask_scheduler, tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: once, python: tests.helpers.workflow:kill_once, params: {marker: "${marker}"},
         outputs: {out: 1.txt}}
      - {id: fine, python: tests.helpers.workflow:write_text, params: {text: ok}, outputs: {out: 2.txt}}
    """,
        variables={"marker": ""},
    )
    out = tmp_path / "out"
    marker = tmp_path / "marker"
    assert run(wf, "--output", out, "--scheduler", dask_scheduler, "--set", f"marker={marker}") == 0
    assert marker.exists(), "the first attempt ran and killed its worker"
    assert statuses(out) == {"once": "done", "fine": "done"}
    assert (out / "1.txt").read_text() == "survived\n"
