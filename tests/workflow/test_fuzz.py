"""Fuzzing the workflow YAML and subjects CSV readers (issue 11): never an internal error.

Thousands of mutated inputs (seeded: ``derandomize``) go through everything `gcomreg run
--dry-run` does before it runs anything: YAML parsing, the schema, planning (variables,
matrix, paths, the click check of every command line) and, for subjects files, the batch
planning. Every outcome must be a plan or a :class:`~gcomreg.errors.GcomregError` (which the
CLI prints as one ``Error:`` line, exit 1); anything else would be exit 3. Each test is
bounded in time (a few seconds on the project's 2-core machine).
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given
from hypothesis import strategies as st

from gcomreg.cli.catalog import ClickCatalog
from gcomreg.cli.main import cli
from gcomreg.errors import GcomregError
from gcomreg.workflow.batch import plan_batch, read_subjects
from gcomreg.workflow.plan import plan_run
from gcomreg.workflow.schema import parse_workflow
from gcomreg.workflow.source import parse_document
from tests.helpers.fuzz import fuzz_test

N_YAML = 1500
N_CSV = 2000
CATALOG = ClickCatalog(cli)

SEEDS = [
    """schema: gcomreg-workflow/1
name: fuzz
vars: {size: 16, methods: [gcom, pa], ref: in.nii.gz, greeting: hi}
profiles: {quick: {size: 8}}
steps:
  - id: est
    command: estimate
    matrix: {method: "${methods}"}
    inputs: {reference: "${ref}", moving: ["${ref}"]}
    outputs: {output: "m/${method}.json"}
    args: {method: "${method}", refine: false, quiet: true}
    timeout: 10m
  - id: t
    python: tests.helpers.workflow:concat
    inputs: {parts: "${est.output}"}
    params: {suffix: "${greeting}"}
    outputs: {out: t.md}
    after: est
""",
    """schema: gcomreg-workflow/1
vars: &v {a: 1, b: [x, y]}
profiles:
  full: {<<: *v}
steps:
  - &s {id: a, python: tests.helpers.workflow:write_text, params: {text: "$${lit} ${a}"}, outputs: {out: a.txt}}
  - {id: raw, command: estimate, inputs: {r: in.nii.gz}, outputs: {m: r.json},
     args: ["${inputs.r}", "${inputs.r}", -o, "${outputs.m}", --method, pa]}
summary: {n: "a.txt:/0"}
""",
]

SPECIALS = [*"&*!|>:{}[],-?#%@`'\"\n\t $<.~", "${", "}", "<<: ", "*v", "&v ", "!!int ", "\x00", "\u2028"]


def _mutate(data: st.DataObject, text: str) -> str:
    n = data.draw(st.integers(1, 8), label="n_edits")
    chars = list(text)
    for _ in range(n):
        kind = data.draw(st.sampled_from(["insert", "delete", "replace", "dup_line", "truncate"]))
        if not chars:
            break
        i = data.draw(st.integers(0, len(chars) - 1))
        if kind == "insert":
            chars[i:i] = list(data.draw(st.sampled_from(SPECIALS)))
        elif kind == "delete":
            del chars[i : i + data.draw(st.integers(1, 12))]
        elif kind == "replace":
            chars[i] = data.draw(st.sampled_from(SPECIALS))
        elif kind == "dup_line":
            lines = "".join(chars).splitlines(keepends=True)
            j = data.draw(st.integers(0, len(lines) - 1))
            lines.insert(j, lines[j])
            chars = list("".join(lines))
        else:
            chars = chars[:i]
    return "".join(chars)


def _plan_yaml(text: str, folder: Path) -> None:
    doc = parse_document(text, label="fuzz.yaml")
    spec = parse_workflow(doc, file=folder / "fuzz.yaml")
    plan_run(spec, out_dir=folder / "out", catalog=CATALOG)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    (d / "in.nii.gz").write_bytes(b"not really an image")
    return d


def test_seed_workflows_are_valid(folder):
    for text in SEEDS:
        _plan_yaml(text, folder)


@fuzz_test(N_YAML, suppress=list(HealthCheck))
@given(data=st.data())
def test_mutated_workflow_files_give_a_plan_or_a_clean_error(folder, data):
    text = _mutate(data, data.draw(st.sampled_from(SEEDS)))
    t0 = time.perf_counter()
    try:
        _plan_yaml(text, folder)
    except GcomregError:
        pass
    assert time.perf_counter() - t0 < 5.0, "one workflow file took too long"


CSV_WORKFLOW = """schema: gcomreg-workflow/1
vars: {text: x, n: 1, src: in.nii.gz}
steps:
  - {id: a, python: tests.helpers.workflow:write_text, params: {text: "${text} ${n}"},
     inputs: {x: "${src}"}, outputs: {out: a.txt}}
"""
CSV_SEEDS = [
    'subject,text,n\ns01,alpha,1\ns02,"be,ta",2\n\ns03,gamma,3\n',
    "id,src\r\nA.1,in.nii.gz\r\nB-2,in.nii.gz\r\n",
]
CSV_SPECIALS = [*',"\n\r;\t =.-_/\\\x00\xff', "\ufeff", "summary.csv", "S01", "..", "${", "[1, 2]"]


_SPECS: dict[Path, object] = {}


def _csv_spec(folder: Path):
    if folder not in _SPECS:
        _SPECS[folder] = parse_workflow(parse_document(CSV_WORKFLOW, label="w.yaml"), file=folder / "w.yaml")
    return _SPECS[folder]


@fuzz_test(N_CSV, suppress=list(HealthCheck))
@given(data=st.data())
def test_mutated_subjects_files_give_subjects_or_a_clean_error(folder, data):
    base = data.draw(st.sampled_from(CSV_SEEDS))
    chars = list(base)
    for _ in range(data.draw(st.integers(1, 6))):
        if not chars:
            break
        i = data.draw(st.integers(0, len(chars) - 1))
        op = data.draw(st.sampled_from(["insert", "delete", "replace"]))
        if op == "insert":
            chars[i:i] = list(data.draw(st.sampled_from(CSV_SPECIALS)))
        elif op == "delete":
            del chars[i : i + data.draw(st.integers(1, 6))]
        else:
            chars[i] = data.draw(st.sampled_from(CSV_SPECIALS))
    raw = "".join(chars).encode("utf-8", errors="surrogatepass")
    if data.draw(st.booleans()):
        raw = raw.replace(b"\xc3\xbf", b"\xff")  # sometimes invalid UTF-8
    path = folder / "subjects.csv"
    path.write_bytes(raw)
    spec = _csv_spec(folder)
    try:
        subjects = read_subjects(path)
        plan_batch(spec, subjects, out_dir=folder / "batch", catalog=CATALOG, subjects_label=str(path))
    except GcomregError:
        pass
