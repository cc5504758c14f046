"""Planning: variables, profiles, --set, matrix expansion, references, command lines."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcomreg.cli.catalog import ClickCatalog
from gcomreg.cli.main import cli
from gcomreg.workflow import load_workflow, plan_run
from gcomreg.workflow.errors import WorkflowValidationError
from gcomreg.workflow.graph import find_cycle, topological_order
from gcomreg.workflow.variables import coerce_like, interpolate, parse_override
from tests.helpers.workflow import write_pair, write_workflow

CATALOG = ClickCatalog(cli)

STUDY = """
schema: gcomreg-workflow/1
name: study
vars:
  size: 128
  noises: [nf, 1M, 0.5M]
  configs: [1, 2]
  seed: 7
  tag: "s${size}"
  refine: false
profiles:
  quick: {size: 64, noises: [nf]}
  full: {}
steps:
  - id: sim
    python: tests.helpers.workflow:write_text
    matrix: {noise: "${noises}", config: "${configs}"}
    params: {text: "${noise}/${config}/${size}", size: "${size}", seed: "${seed}",
             flag: "${refine}"}
    outputs: {out: "sim/${noise}_c${config}.txt"}
  - id: table
    python: tests.helpers.workflow:concat
    inputs: {parts: "${sim.out}"}
    params: {suffix: "${tag}-${profile}-$${literal}"}
    outputs: {out: table.txt}
"""


def plan(tmp_path, text=STUDY, *sets: str, out: str = "out"):
    wf = write_workflow(tmp_path, text)
    return plan_run(
        load_workflow(wf),
        out_dir=tmp_path / out,
        catalog=CATALOG,
        overrides=[parse_override(s) for s in sets],
    )


def test_matrix_expands_in_written_order_with_ids_and_typed_values(tmp_path):
    p = plan(tmp_path)
    ids = [s.id for s in p.steps]
    assert ids == [
        "sim[noise=nf,config=1]",
        "sim[noise=nf,config=2]",
        "sim[noise=1M,config=1]",
        "sim[noise=1M,config=2]",
        "sim[noise=0.5M,config=1]",
        "sim[noise=0.5M,config=2]",
        "table",
    ]
    first = p.steps[0]
    assert first.matrix == {"noise": "nf", "config": 1}
    assert first.params == {"text": "nf/1/128", "size": 128, "seed": 7, "flag": False}
    assert first.outputs["out"] == tmp_path / "out" / "sim" / "nf_c1.txt"
    assert first.seeds == {"seed": 7}
    table = p.step("table")
    assert table.deps == frozenset(ids[:-1])
    assert table.inputs["parts"] == [s.outputs["out"] for s in p.steps[:-1]]
    assert table.input_matrix["parts"][2] == {"noise": "1M", "config": 1}
    assert table.params["suffix"] == "s128-full-${literal}"
    assert p.profile == "full"


def test_profile_and_set_override_in_order_with_types(tmp_path):
    p = plan(tmp_path, STUDY, "profile=quick")
    assert [s.id for s in p.steps] == ["sim[noise=nf,config=1]", "sim[noise=nf,config=2]", "table"]
    assert p.steps[0].params["size"] == 64 and p.variables["tag"] == "s64"
    p = plan(tmp_path, STUDY, "profile=quick", "size=32", "configs=[3]", "refine=true", "noises=[1M]")
    assert [s.id for s in p.steps] == ["sim[noise=1M,config=3]", "table"]
    assert p.steps[0].params == {"text": "1M/3/32", "size": 32, "seed": 7, "flag": True}
    assert p.overrides == {"size": 32, "configs": [3], "refine": True, "noises": ["1M"]}


def test_override_values_take_the_type_of_the_default():
    assert coerce_like(7, "s", text="007") == "007"
    assert coerce_like(3, 0.5) == 3.0 and isinstance(coerce_like(3, 0.5), float)
    assert coerce_like(["a"], []) == ["a"]
    for bad, default in ((0.5, 3), ("x", 3), (1, True), ("a", [1])):
        with pytest.raises(ValueError):
            coerce_like(bad, default)


def test_interpolation_keeps_the_type_of_a_whole_placeholder():
    scope = {"n": 3, "xs": [1, 2], "f": 0.5, "b": True}
    assert interpolate("${n}", scope.__getitem__) == 3
    assert interpolate("${xs}", scope.__getitem__) == [1, 2]
    assert interpolate("n=${n} f=${f} b=${b}", scope.__getitem__) == "n=3 f=0.5 b=true"
    assert interpolate({"a": ["${n}", "$${n}"]}, scope.__getitem__) == {"a": [3, "${n}"]}


def test_invocation_digest_does_not_depend_on_the_output_folder(tmp_path):
    a = plan(tmp_path, STUDY, out="one")
    b = plan(tmp_path, STUDY, out="two")
    c = plan(tmp_path, STUDY, "seed=8", out="two")
    assert [s.spec_digest for s in a.steps] == [s.spec_digest for s in b.steps]
    assert a.steps[0].spec_digest != c.steps[0].spec_digest
    assert a.step("table").spec_digest == c.step("table").spec_digest


def test_command_line_of_an_estimate_step(tmp_path):
    ref, mov, _ = write_pair(tmp_path / "data", size=8)
    text = """
    schema: gcomreg-workflow/1
    vars: {method: pa}
    steps:
      - id: est
        command: estimate
        inputs: {reference: data/ref.nii.gz, moving: [data/mov.nii.gz]}
        outputs: {output: est/motion.json, itk-out: est/mov.tfm}
        args: {method: "${method}", refine: false, powers: 6, quiet: true}
      - id: raw
        command: estimate
        inputs: {ref: data/ref.nii.gz, mov: data/mov.nii.gz}
        outputs: {motion: raw.json}
        args: ["${inputs.ref}", "${inputs.mov}", -o, "${outputs.motion}", --method, pa, -q]
    """
    p = plan(tmp_path, text)
    out = tmp_path / "out"
    assert p.step("est").argv == [
        "estimate",
        "--output",
        str(out / "est/motion.json"),
        "--method",
        "pa",
        "--no-refine",
        "--powers",
        "6",
        "--itk-out",
        str(out / "est/mov.tfm"),
        "--quiet",
        "--",
        str(ref),
        str(mov),
    ]
    assert p.step("raw").argv == [
        "estimate",
        str(ref),
        str(mov),
        "-o",
        str(out / "raw.json"),
        "--method",
        "pa",
        "-q",
    ]


def test_relative_inputs_prefer_outputs_then_the_workflow_folder(tmp_path):
    (tmp_path / "a.txt").write_text("beside the workflow\n")
    text = """
    schema: gcomreg-workflow/1
    steps:
      - {id: make, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: b.txt}}
      - {id: use, python: tests.helpers.workflow:concat, inputs: {parts: [a.txt, b.txt]},
         outputs: {out: c.txt}}
      - {id: late, python: tests.helpers.workflow:write_text, params: {text: y}, after: use}
    """
    p = plan(tmp_path, text)
    assert p.step("use").inputs["parts"] == [tmp_path / "a.txt", tmp_path / "out" / "b.txt"]
    assert p.step("use").deps == {"make"}
    assert p.step("late").deps == {"use"}


def test_a_folder_output_feeds_inputs_inside_it(tmp_path):
    text = """
    schema: gcomreg-workflow/1
    steps:
      - {id: use, python: tests.helpers.workflow:concat, inputs: {parts: series/0.txt},
         outputs: {out: c.txt}}
      - {id: series, python: tests.helpers.workflow:write_text, params: {text: x}, outputs: {out: series}}
    """
    p = plan(tmp_path, text)
    assert [s.id for s in p.steps] == ["series", "use"]
    assert p.step("use").deps == {"series"}


def test_batch_variables_and_builtins(tmp_path):
    text = """
    schema: gcomreg-workflow/1
    steps:
      - id: a
        python: tests.helpers.workflow:write_text
        params: {text: "${subject} ${workflow} ${out} ${workflow_dir}"}
        outputs: {out: a.txt}
    """
    wf = write_workflow(tmp_path, text)
    p = plan_run(load_workflow(wf), out_dir=tmp_path / "o" / "s1", catalog=CATALOG, label="s1")
    assert p.steps[0].params["text"] == f"s1 wf {tmp_path / 'o' / 's1'} {tmp_path}"
    with pytest.raises(WorkflowValidationError, match=r"\$\{subject\}: undefined variable"):
        plan_run(load_workflow(wf), out_dir=tmp_path / "o", catalog=CATALOG)


def test_graph_order_and_cycle_detection():
    deps = {"a": set(), "b": {"a"}, "c": {"a"}, "d": {"b", "c"}}
    assert topological_order(deps, ["d", "c", "b", "a"]) == ["a", "c", "b", "d"]
    assert find_cycle(deps, list(deps)) is None
    cyc = {"a": {"c"}, "b": {"a"}, "c": {"b"}, "x": set()}
    assert find_cycle(cyc, list(cyc)) == ["a", "c", "b", "a"]
    with pytest.raises(ValueError):
        topological_order(cyc, list(cyc))


def test_absolute_output_paths_inside_the_out_folder_are_allowed(tmp_path):
    text = """
    schema: gcomreg-workflow/1
    steps:
      - {id: a, python: tests.helpers.workflow:write_text, params: {text: x},
         outputs: {out: "${out}/sub/a.txt"}}
    """
    p = plan(tmp_path, text)
    assert p.steps[0].outputs["out"] == Path(tmp_path / "out" / "sub" / "a.txt")
