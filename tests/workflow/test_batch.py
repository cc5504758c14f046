"""Batches on the local process pool: one run per subject, the summary, faults and re-runs."""

from __future__ import annotations

import csv
import json

import pytest

from gcomreg.workflow.batch import json_pointer, read_subjects
from gcomreg.workflow.errors import WorkflowError
from tests.helpers.workflow import calls, provenance, run, statuses, write_steps, write_workflow

BATCH = """
schema: gcomreg-workflow/1
name: toybatch
vars: {text: x, fail: false, extra: "", log: ""}
summary:
  length: result.json:/length
  first: "result.json:/items/0"
  missing: result.json:/nope
steps:
  - {id: a, python: tests.helpers.workflow:write_text, params: {text: "${subject}-${text}", log: "${log}"},
     outputs: {out: a.txt}}
  - {id: r, python: tests.helpers.workflow:json_result, inputs: {parts: [a.txt]},
     params: {fail: "${fail}", log: "${log}"}, outputs: {out: result.json}}
"""


def write_csv(path, rows):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerows(rows)
    return path


def read_summary(path):
    with path.open(newline="") as f:
        return {row["subject"]: row for row in csv.DictReader(f)}


@pytest.fixture
def batch(tmp_path):
    wf = write_workflow(tmp_path, BATCH)
    log = tmp_path / "calls.txt"
    subjects = write_csv(
        tmp_path / "subjects.csv",
        [
            ["subject", "text", "fail"],
            ["s1", "alpha", "false"],
            ["s2", "beta", "true"],
            ["s3", "gamma", "false"],
        ],
    )
    return wf, subjects, tmp_path / "out", log


@pytest.mark.slow
def test_one_run_per_subject_a_summary_and_isolated_failures(capsys, batch):
    wf, subjects, out, log = batch
    assert run(wf, "--subjects", subjects, "--output", out, "--set", f"log={log}", "--jobs", "2") == 1
    err = capsys.readouterr().err
    assert "Error: 1 of 3 subjects did not finish (s2: failed)" in err
    summary = read_summary(out / "summary.csv")
    assert list(summary) == ["s1", "s2", "s3"]
    assert summary["s1"]["status"] == "done" and summary["s3"]["status"] == "done"
    assert summary["s1"]["length"] == str(len("s1-alpha\n")) and summary["s3"]["first"] == "s3-gamma"
    assert summary["s1"]["missing"] == "" and "missing: result.json has no /nope" in summary["s1"]["message"]
    assert summary["s2"]["status"] == "failed"
    assert "asked to fail" in summary["s2"]["message"]
    assert summary["s2"]["done"] == "1" and summary["s2"]["failed"] == "1"
    assert statuses(out / "s2") == {"a": "done", "r": "failed"}
    assert provenance(out / "s1")["subject"] == "s1"
    assert provenance(out / "s1")["variables"]["text"] == "alpha"
    meta = json.loads((out / "batch.json").read_text())
    assert [s["status"] for s in meta["subjects"]] == ["done", "failed", "done"]
    assert meta["environment"]["gcomreg"]["code_sha256"]


@pytest.mark.slow
def test_a_rerun_does_only_what_failed_or_changed(batch):
    wf, subjects, out, log = batch
    assert run(wf, "--subjects", subjects, "--output", out, "--set", f"log={log}") == 1
    assert sorted(calls(log)) == ["a", "a", "a", "r", "r", "r"]
    write_csv(
        subjects,
        [
            ["subject", "text", "fail"],
            ["s1", "alpha", "false"],
            ["s2", "beta", "false"],
            ["s3", "GAMMA", "false"],
        ],
    )
    log.unlink()
    assert run(wf, "--subjects", subjects, "--output", out, "--set", f"log={log}") == 0
    assert statuses(out / "s1") == {"a": "skipped", "r": "skipped"}
    assert statuses(out / "s2") == {"a": "skipped", "r": "done"}
    assert statuses(out / "s3") == {"a": "done", "r": "done"}
    assert sorted(calls(log)) == ["a", "r", "r"]
    assert read_summary(out / "summary.csv")["s3"]["first"] == "s3-GAMMA"


@pytest.mark.slow
def test_an_invalid_subject_is_recorded_and_the_others_run(tmp_path):
    wf = write_steps(
        tmp_path,
        """
      - {id: c, python: tests.helpers.workflow:concat, inputs: {parts: "${src}"}, outputs: {out: c.txt}}
    """,
        variables={"src": ""},
    )
    (tmp_path / "ok.txt").write_text("ok\n")
    subjects = write_csv(tmp_path / "s.csv", [["id", "src"], ["p1", "ok.txt"], ["p2", "gone.txt"]])
    out = tmp_path / "out"
    assert run(wf, "--subjects", subjects, "--output", out) == 1
    summary = read_summary(out / "summary.csv")
    assert summary["p1"]["status"] == "done" and (out / "p1" / "c.txt").read_text() == "ok\n"
    assert summary["p2"]["status"] == "invalid"
    assert "'gone.txt' is not produced by any step and does not exist" in summary["p2"]["message"]
    assert not (out / "p2").exists()


def test_subjects_files_are_checked(capsys, tmp_path):
    wf = write_workflow(tmp_path, BATCH)
    cases = [
        ([["name", "text"], ["a", "b"]], "s.csv:1: no 'subject' (or 'id') column"),
        ([["subject", "text"], ["a", "x"], ["a", "y"]], "s.csv:3: subject 'a' is also on line 2"),
        ([["subject", "text"], ["a b", "x"]], "s.csv:2: subject 'a b': use letters"),
        (
            [["subject", "colour"], ["a", "red"]],
            "s.csv:1: column 'colour': is not a variable of workflow",
        ),
        ([["subject", "text"], ["a", "x", "y"]], "s.csv:2: more cells than columns"),
    ]
    for rows, message in cases:
        write_csv(tmp_path / "s.csv", rows)
        assert run(wf, "--subjects", tmp_path / "s.csv", "--output", tmp_path / "out", "--dry-run") == 1
        assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_subject_cells_are_typed_like_the_defaults(tmp_path):
    path = write_csv(tmp_path / "s.csv", [["subject", "n"], ["007", "12"], [" s2 ", " 3 "], ["", ""]])
    subjects = read_subjects(path)
    assert [(s.id, s.line, s.values) for s in subjects] == [
        ("007", 2, {"n": "12"}),
        ("s2", 3, {"n": "3"}),
    ]
    with pytest.raises(WorkflowError, match="no such subjects file"):
        read_subjects(tmp_path / "none.csv")


def test_dry_run_of_a_batch_lists_every_subject(capsys, batch):
    wf, subjects, out, _ = batch
    assert run(wf, "--subjects", subjects, "--output", out, "--dry-run") == 0
    text = capsys.readouterr().out
    assert "6 step(s) would run, 0 would be skipped." in text
    assert all(s in text for s in ("s1", "s2", "s3"))
    assert not out.exists()


def test_json_pointer():
    doc = {"a": [{"b/c": 1, "m~n": 2}], "": 3}
    assert json_pointer(doc, "/a/0/b~1c") == 1
    assert json_pointer(doc, "/a/0/m~0n") == 2
    for bad in ("/a/1", "/x", "/a/x"):
        with pytest.raises(KeyError):
            json_pointer(doc, bad)
