"""Validation before anything runs: every message names the file, the line and the key."""

from __future__ import annotations

import pytest

from tests.helpers.workflow import run, write_pair, write_workflow

HEAD = "schema: gcomreg-workflow/1\n"


def error_of(capsys, tmp_path, text: str, *extra: str) -> str:
    wf = write_workflow(tmp_path, text)
    status = run(wf, "--output", tmp_path / "out", "--dry-run", *extra)
    err = capsys.readouterr().err
    assert status != 0, err
    assert not (tmp_path / "out").exists(), "validation must not write anything"
    lines = [ln for ln in err.splitlines() if ln.startswith("Error: ")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def images(tmp_path):
    ref, mov, _ = write_pair(tmp_path, size=16)
    return ref, mov


def doc(*lines: str) -> str:
    """A workflow text: the schema line (line 1), then ``lines`` (lines 2, 3, ...)."""
    return HEAD + "\n".join(lines) + "\n"


PY = "python: tests.helpers.workflow"
CASES = [
    # (workflow text, fragments the "Error: ..." line must contain)
    (doc("stpes: []"), ["wf.yaml:2: stpes: unknown key", "did you mean 'steps'"]),
    (
        f"steps:\n  - {{id: a, {PY}:write_text, outputs: {{out: a.txt}}}}\n",
        ["wf.yaml:1:", "missing required key 'schema'"],
    ),
    (
        doc("steps:", "  - id: a", "    pyton: workflow_helpers:write_text"),
        ["wf.yaml:4: steps[0].pyton: unknown key in a step", "did you mean 'python'"],
    ),
    (
        doc("steps:", f"  - {PY}:write_text"),
        ["wf.yaml:3: steps[0]: missing required key 'id'"],
    ),
    (
        doc("steps:", "  - id: a", "    command: estimate", f"    {PY}:write_text"),
        ["wf.yaml:3: steps[0]: a step needs exactly one of 'command'"],
    ),
    (
        doc("steps:", "  - id: a", "    command: estimat"),
        ["wf.yaml:4: steps[0].command: 'estimat' is not a gcomreg subcommand", "'estimate'?"],
    ),
    (
        doc("steps:", "  - id: a", f"    {PY}:nothing_here", "    outputs: {out: a.txt}"),
        ["wf.yaml:4: steps[0].python: module 'tests.helpers.workflow' has no function 'nothing_here'"],
    ),
    (
        doc("steps:", "  - id: a", "    python: no_such_module_xyz:f"),
        ["wf.yaml:4: steps[0].python: cannot find module 'no_such_module_xyz'"],
    ),
    (
        doc("steps:", "  - id: a", f"    {PY}:write_text", "    outputs: out.txt"),
        ["wf.yaml:5: steps[0].outputs: outputs must be a mapping"],
    ),
    (
        doc(
            "vars: {n: 3}",
            "steps:",
            "  - id: a",
            f"    {PY}:write_text",
            "    params: {text: '${m}'}",
            "    outputs: {out: a.txt}",
        ),
        ["wf.yaml:6: steps[0].params.text: ${m}: undefined variable"],
    ),
    (
        doc("vars: {a: '${b}', b: '${a}'}", "steps:", f"  - {{id: s, {PY}:write_text}}"),
        ["wf.yaml:2: vars.", "cycle"],
    ),
    (
        doc(
            "steps:",
            "  - id: a",
            f"    {PY}:concat",
            "    inputs: {parts: nowhere.txt}",
            "    outputs: {out: a.txt}",
        ),
        [
            "wf.yaml:5: steps[0].inputs.parts: 'nowhere.txt' is not produced by any step",
            "and does not exist",
        ],
    ),
    (
        doc(
            "steps:",
            f"  - {{id: a, {PY}:concat, inputs: {{parts: b.txt}}, outputs: {{out: a.txt}}}}",
            f"  - {{id: b, {PY}:concat, inputs: {{parts: a.txt}}, outputs: {{out: b.txt}}}}",
        ),
        ["wf.yaml:3: steps[0]: steps depend on each other in a cycle: a → b → a"],
    ),
    (
        doc(
            "steps:",
            f"  - {{id: a, {PY}:write_text, outputs: {{out: x.txt}}}}",
            f"  - {{id: b, {PY}:write_text, outputs: {{out: x.txt}}}}",
        ),
        ["wf.yaml:4: steps[1].outputs.out:", "is also an output of step 'a'"],
    ),
    (
        doc("steps:", f"  - {{id: a, {PY}:write_text, outputs: {{out: ../x.txt}}}}"),
        ["wf.yaml:3: steps[0].outputs.out: '../x.txt': outputs must lie inside the output folder"],
    ),
    (
        doc("steps:", f"  - {{id: a, {PY}:write_text}}", f"  - {{id: a, {PY}:write_text}}"),
        ["wf.yaml:4: steps[1].id: duplicate step id 'a'"],
    ),
    (
        doc("steps:", "  - id: a", f"    {PY}:write_text", "    id: b"),
        ["wf.yaml:5: steps[0].id: duplicate key"],
    ),
    (doc("steps:", "  - id: a", "    python: [workflow_helpers"), ["wf.yaml:5: not valid YAML"]),
    (
        doc(
            "vars: {noise: nf}",
            "steps:",
            "  - id: a",
            f"    {PY}:write_text",
            "    matrix: {noise: [a, b]}",
        ),
        ["wf.yaml:6: steps[0].matrix.noise: 'noise' is also a workflow variable"],
    ),
    (
        doc("steps:", f"  - {{id: a, {PY}:write_text, after: [zz]}}"),
        ["wf.yaml:3: steps[0].after: no step has the id 'zz'"],
    ),
    (
        doc("steps:", "  - id: a", f"    {PY}:concat", "    inputs: {parts: '${b.out}'}"),
        ["wf.yaml:5: steps[0].inputs.parts: ${b.out}: no step has the id 'b'"],
    ),
    (
        doc("steps:", "  - id: a", f"    {PY}:write_text", "    args: {x: 1}"),
        ["wf.yaml:5: steps[0].args: a python step takes 'params'"],
    ),
    (
        doc("profiles: {quick: {size: 3}}", "steps:", f"  - {{id: a, {PY}:write_text}}"),
        [
            "wf.yaml:2: profiles.quick.size: profile 'quick' sets 'size'",
            "which is not declared under vars",
        ],
    ),
]


@pytest.mark.parametrize(("text", "fragments"), CASES, ids=[f"case{i}" for i in range(len(CASES))])
def test_structure_and_plan_errors_name_file_line_and_key(capsys, tmp_path, text, fragments):
    line = error_of(capsys, tmp_path, text)
    for frag in fragments:
        assert frag in line, line


def test_estimate_arguments_are_checked_against_the_click_command(capsys, tmp_path, images):
    ref, mov = images
    text = f"""
    schema: gcomreg-workflow/1
    steps:
      - id: est
        command: estimate
        inputs: {{reference: {ref}, moving: [{mov}]}}
        outputs: {{output: motion.json}}
        args:
          method: gcom
          powerz: 4
      - id: est2
        command: estimate
        inputs: {{reference: {ref}}}
        args:
          method: bogus
          refine: 3
          itk_out: x.tfm
    """
    line = error_of(capsys, tmp_path, text)
    assert "wf.yaml:9: steps[0].args.powerz: 'gcomreg estimate' has no parameter 'powerz'" in line
    assert "did you mean 'powers'" in line
    assert (
        "wf.yaml:10: steps[1]: 'gcomreg estimate' needs --output (declare 'output' under inputs or outputs)"
    ) in line
    assert "wf.yaml:14: steps[1].args.method: Invalid value for '--method': 'bogus' is not one of" in line
    assert "wf.yaml:15: steps[1].args.refine: --refine is a flag: write true or false" in line
    assert "wf.yaml:16: steps[1].args.itk_out: 'itk_out' is a file parameter" in line


def test_set_errors_name_the_option(capsys, tmp_path):
    text = (
        HEAD + "vars: {size: 64, label: a}\nprofiles: {quick: {size: 8}}\nsteps:\n"
        "  - {id: a, python: tests.helpers.workflow:write_text, params: {text: '${size}'}}\n"
    )
    assert "Error: --set sise: the workflow has no variable 'sise'" in error_of(
        capsys, tmp_path, text, "--set", "sise=3"
    )
    assert "Error: --set size: 'big': expected an integer (the default is 64)" in error_of(
        capsys, tmp_path, text, "--set", "size=big"
    )
    assert "Error: --set profile: 'slow' is not a profile of this workflow (quick)" in error_of(
        capsys, tmp_path, text, "--set", "profile=slow"
    )


def test_matrix_error_names_the_expansion(capsys, tmp_path):
    text = (
        HEAD + "steps:\n  - id: a\n    python: tests.helpers.workflow:concat\n    matrix: {k: [1, 2]}\n"
        "    inputs: {parts: 'in_${k}.txt'}\n    outputs: {out: 'a_${k}.txt'}\n"
    )
    (tmp_path / "in_1.txt").write_text("1")
    line = error_of(capsys, tmp_path, text)
    assert "wf.yaml:6: steps[0].inputs.parts (a[k=2]): 'in_2.txt' is not produced by any step" in line
    assert "a[k=1]" not in line


def test_every_problem_of_a_phase_is_reported_together(capsys, tmp_path):
    text = HEAD + "stepz: 1\ndescription: [1]\nsteps:\n  - {id: a, comand: estimate}\n"
    line = error_of(capsys, tmp_path, text)
    assert "wf.yaml:2: stepz: unknown key" in line
    assert "wf.yaml:3: description: must be a string" in line
    assert "wf.yaml:5: steps[0].comand: unknown key in a step" in line


def test_a_missing_workflow_file_is_one_error_line(capsys, tmp_path):
    assert run(tmp_path / "absent.yaml", "--dry-run") == 1
    assert "absent.yaml: no such workflow file" in capsys.readouterr().err
