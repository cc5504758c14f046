"""The workflow schema as data (issue 17): ``workflow.schema.json`` and the messages made from it.

The schema file is package data and a valid draft 2020-12 JSON Schema; the Python names taken
from it agree with it; every kind of structural error gives ``FILE:LINE: key.path: message``
(sorted by line, never a traceback); the shipped workflows validate.
"""

from __future__ import annotations

import itertools
import json
import re
from importlib import resources
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from gcomreg.workflow import schema
from gcomreg.workflow.errors import WorkflowValidationError
from gcomreg.workflow.schema import load_workflow, parse_workflow
from gcomreg.workflow.source import parse_document

ROOT = Path(__file__).resolve().parents[2]
DEFS = schema.JSON_SCHEMA["$defs"]
STEP = DEFS["step"]["properties"]


def issues_of(text: str) -> list[str]:
    """The ``wf.yaml:LINE: ...`` issues of a document (``[]`` when it is valid)."""
    try:
        parse_workflow(parse_document(text, label="wf.yaml"), file="wf.yaml")
    except WorkflowValidationError as exc:
        return [str(i) for i in exc.issues]
    return []


def test_the_schema_is_package_data_and_valid_json_schema():
    text = resources.files("gcomreg.workflow").joinpath("workflow.schema.json").read_text(encoding="utf-8")
    loaded = json.loads(text)
    Draft202012Validator.check_schema(loaded)
    assert loaded == schema.JSON_SCHEMA
    assert loaded["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert '[tool.setuptools.package-data]\n"gcomreg.workflow" = ["workflow.schema.json"]' in pyproject, (
        "not in a wheel"
    )


def test_the_python_names_agree_with_the_schema():
    assert schema.SCHEMA == "gcomreg-workflow/1"
    assert STEP["matrix"]["propertyNames"]["$ref"] == "#/$defs/variable_name"
    assert schema.JSON_SCHEMA["properties"]["vars"]["propertyNames"]["$ref"] == "#/$defs/variable_name"
    assert STEP["inputs"]["$ref"] == STEP["outputs"]["$ref"] == "#/$defs/files"
    assert DEFS["files"]["propertyNames"]["$ref"] == "#/$defs/file_key"
    assert STEP["id"]["$ref"] == "#/$defs/step_id"
    assert schema.NAME_RE.pattern == DEFS["variable_name"]["pattern"] == r"^[A-Za-z_][A-Za-z0-9_]*$"
    assert schema.STEP_ID_RE.pattern == DEFS["step_id"]["pattern"] == r"^[A-Za-z_][A-Za-z0-9_-]*$"
    assert schema.FILE_KEY_RE.pattern == DEFS["file_key"]["pattern"]
    assert schema.PYTHON_TARGET_RE.pattern == STEP["python"]["pattern"]
    assert schema.WORKFLOW_NAME_RE.pattern == schema.JSON_SCHEMA["properties"]["name"]["pattern"]
    assert schema.BUILTIN_VARIABLES == ("out", "workflow", "workflow_dir", "profile")
    assert schema.RESERVED_NAMESPACES == ("inputs", "outputs")
    var_names = schema.JSON_SCHEMA["properties"]["vars"]["propertyNames"]
    assert tuple(var_names["not"]["enum"]) == schema.BUILTIN_VARIABLES + schema.RESERVED_NAMESPACES
    assert f"(built-ins: {', '.join(schema.BUILTIN_VARIABLES)})" in var_names["x-message"]["not"]
    assert schema.TOP_KEYS[0] == "schema" and "steps" in schema.TOP_KEYS and "timeout" in schema.STEP_KEYS
    for text in json.dumps(schema.JSON_SCHEMA).split('"'):  # every message naming a format names this one
        assert "gcomreg-workflow/" not in text or schema.SCHEMA in text


NAMES = ["a", "_x", "x1", "A_b", "step-2", "a.b", "1a", "-a", "", "a b", "é", "a\n", "a:b", "x.y-z", "0"]


@pytest.mark.parametrize("name", NAMES)
def test_the_python_patterns_accept_what_the_schema_accepts(name):
    """A name's fate under each Python pattern is its fate in a document checked by the schema."""
    cases = [
        (schema.NAME_RE, {"vars": {name: 1}}),
        (schema.STEP_ID_RE, {"steps": [{"id": name, "command": "estimate"}]}),
        (schema.FILE_KEY_RE, {"steps": [{"id": "a", "command": "estimate", "inputs": {name: "x"}}]}),
        (schema.PYTHON_TARGET_RE, {"steps": [{"id": "a", "python": f"m.{name}:f"}]}),
        (schema.WORKFLOW_NAME_RE, {"name": name}),
    ]
    for pattern, extra in cases:
        document = {"schema": schema.SCHEMA, "steps": [{"id": "s", "command": "estimate"}], **extra}
        errors = list(Draft202012Validator(schema.JSON_SCHEMA).iter_errors(document))
        target = f"m.{name}:f" if pattern is schema.PYTHON_TARGET_RE else name
        assert (pattern.search(target) is not None) == (not errors), (pattern.pattern, name, errors)


HEAD = "schema: gcomreg-workflow/1\n"
STEPS = "steps:\n  - {id: a, command: estimate}\n"
PY = "python: tests.helpers.workflow:write_text"
#: (document, the issue it must give: exactly, or a prefix ending in '…')
BAD = [
    ("[1, 2]\n", "wf.yaml:1: a workflow is a mapping with at least 'schema: gcomreg-workflow/1' and 'steps:'"),
    ("", "wf.yaml: a workflow is a mapping with at least 'schema: gcomreg-workflow/1' and 'steps:'"),
    (STEPS, "wf.yaml:1: missing required key 'schema' (write 'schema: gcomreg-workflow/1')"),
    (HEAD, "wf.yaml:1: missing required key 'steps'"),
    ("schema: gcomreg-workflow/2\n" + STEPS, "wf.yaml:1: schema: 'gcomreg-workflow/2' is not supported (this …"),
    (HEAD + "sumary: {}\n" + STEPS, "wf.yaml:2: sumary: unknown key in the workflow; did you mean 'summary'? …"),
    (HEAD + "name: a/b\n" + STEPS, "wf.yaml:2: name: 'a/b': a workflow name is letters, digits, '_', '-' and '.'"),
    (HEAD + "description: 3\n" + STEPS, "wf.yaml:2: description: must be a string"),
    (HEAD + "vars: [a]\n" + STEPS, "wf.yaml:2: vars: vars must be a mapping (key: value), got a list"),
    (HEAD + "vars: {2x: 1}\n" + STEPS, "wf.yaml:2: vars.2x: a variable name is letters, digits and '_', …"),
    (HEAD + "vars: {out: 1}\n" + STEPS, "wf.yaml:2: vars.out: 'out' is a built-in variable (built-ins: out, …"),
    (HEAD + "vars: {inputs: 1}\n" + STEPS, "wf.yaml:2: vars.inputs: 'inputs' is a built-in variable …"),
    (HEAD + "profiles: 3\n" + STEPS, "wf.yaml:2: profiles: profiles must be a mapping (key: value), got an integer"),
    (HEAD + "profiles: {q: [1]}\n" + STEPS, "wf.yaml:2: profiles.q: profile 'q' must be a mapping (key: value), …"),
    (HEAD + "profiles:\n  q:\n    n: 1\n" + STEPS, "wf.yaml:4: profiles.q.n: profile 'q' sets 'n', which is not …"),
    (
        HEAD + "default_profile: q\n" + STEPS,
        "wf.yaml:2: default_profile: 'q' is not one of the profiles (none declared)",
    ),
    (
        HEAD + "default_profile: [q]\n" + STEPS,
        "wf.yaml:2: default_profile: default_profile must be a profile name, got a list",
    ),
    (HEAD + "summary: {a: b.json}\n" + STEPS, "wf.yaml:2: summary.a: expected 'path/to/file.json:/json/pointer'"),
    (HEAD + "summary: [a]\n" + STEPS, "wf.yaml:2: summary: summary must be a mapping (key: value), got a list"),
    (HEAD + "steps: []\n", "wf.yaml:2: steps: steps must be a non-empty list"),
    (HEAD + "steps: {a: 1}\n", "wf.yaml:2: steps: steps must be a non-empty list"),
    (HEAD + "steps:\n  - estimate\n", "wf.yaml:3: steps[0]: a step must be a mapping, got a string"),
    (HEAD + "steps:\n  - {command: estimate}\n", "wf.yaml:3: steps[0]: missing required key 'id'"),
    (HEAD + "steps:\n  - id: a\n    comand: x\n", "wf.yaml:4: steps[0].comand: unknown key in a step; did you mean …"),
    (HEAD + "steps:\n  - {id: 7, command: x}\n", "wf.yaml:3: steps[0].id: 7: a step id is letters, digits, '_' and …"),
    (HEAD + "steps:\n  - {id: a.b, command: x}\n", "wf.yaml:3: steps[0].id: 'a.b': a step id is letters, …"),
    (
        HEAD + "steps:\n  - {id: outputs, command: x}\n",
        "wf.yaml:3: steps[0].id: 'outputs' is reserved (it names ${outputs.NAME} …",
    ),
    (HEAD + "steps:\n  - {id: a}\n", "wf.yaml:3: steps[0]: a step needs exactly one of 'command' (a gcomreg …"),
    (HEAD + "steps:\n  - {id: a, command: x, " + PY + "}\n", "wf.yaml:3: steps[0]: a step needs exactly one of …"),
    (HEAD + "steps:\n  - {id: a, command: [x]}\n", "wf.yaml:3: steps[0].command: command must be a string, got a list"),
    (
        HEAD + "steps:\n  - {id: a, python: os.path}\n",
        "wf.yaml:3: steps[0].python: 'os.path': expected 'package.module:function'",
    ),
    (HEAD + "steps:\n  - {id: a, python: 3}\n", "wf.yaml:3: steps[0].python: python must be a string, got an integer"),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", outputs: x}\n",
        "wf.yaml:3: steps[0].outputs: outputs must be a mapping (key: value), got a string",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", inputs: {a.b: x}}\n",
        "wf.yaml:3: steps[0].inputs.a.b: names are letters, digits, '_' and '-', …",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", inputs: {x: 3}}\n",
        "wf.yaml:3: steps[0].inputs.x: a path (string) or a non-empty list of paths, got an integer",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", inputs: {x: []}}\n",
        "wf.yaml:3: steps[0].inputs.x: a path (string) or a non-empty list of paths, got a list",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", inputs: {x: [a, 1]}}\n",
        "wf.yaml:3: steps[0].inputs.x: a path (string) or a non-empty …",
    ),
    (
        HEAD + "steps:\n  - id: a\n    " + PY + "\n    inputs: {x: a}\n    outputs: {x: b}\n",
        "wf.yaml:6: steps[0].outputs.x: 'x' is declared both as an input and an output",
    ),
    (
        HEAD + "steps:\n  - {id: a, command: x, args: 3}\n",
        "wf.yaml:3: steps[0].args: args must be a mapping of the subcommand's parameters or a list of …",
    ),
    (
        HEAD + "steps:\n  - id: a\n    command: x\n    args: [a, {b: 1}]\n",
        "wf.yaml:5: steps[0].args[1]: a command-line token must be a scalar, got a mapping",
    ),
    (
        HEAD + "steps:\n  - id: a\n    command: x\n    args: [a, null]\n",
        "wf.yaml:5: steps[0].args[1]: a command-line token must be a scalar, got nothing (null)",
    ),
    (
        HEAD + "steps:\n  - id: a\n    command: x\n    inputs: {r: a}\n    args:\n      r: 1\n",
        "wf.yaml:7: steps[0].args.r: 'r' is also declared under inputs or outputs",
    ),
    (
        HEAD + "steps:\n  - id: a\n    " + PY + "\n    args: {x: 1}\n",
        "wf.yaml:5: steps[0].args: a python step takes 'params' (a command step takes 'args')",
    ),
    (
        HEAD + "steps:\n  - id: a\n    command: x\n    params: {x: 1}\n",
        "wf.yaml:5: steps[0].params: a command step takes 'args' (a python step takes 'params')",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", params: [1]}\n",
        "wf.yaml:3: steps[0].params: params must be a mapping (key: value), got a list",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: [1]}\n",
        "wf.yaml:3: steps[0].matrix: matrix must be a mapping (key: value), got a list",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: {a-b: [1]}}\n",
        "wf.yaml:3: steps[0].matrix.a-b: a matrix key is a variable name (letters, digits, '_')",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: {profile: [1]}}\n",
        "wf.yaml:3: steps[0].matrix.profile: 'profile' is a built-in variable",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: {k: []}}\n",
        "wf.yaml:3: steps[0].matrix.k: an empty list would remove the step",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: {k: 0}}\n",
        "wf.yaml:3: steps[0].matrix.k: a count N takes the values 0..N-1; got 0",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", matrix: {k: true}}\n",
        "wf.yaml:3: steps[0].matrix.k: a list of values, a count, or '${variable}' holding one; got a boolean",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", after: {a: 1}}\n",
        "wf.yaml:3: steps[0].after: a step id or a list of step ids, got a mapping",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", after: [b, 1]}\n",
        "wf.yaml:3: steps[0].after[1]: must be a string, got an integer",
    ),
    (HEAD + "steps:\n  - {id: a, " + PY + ", description: [x]}\n", "wf.yaml:3: steps[0].description: must be a string"),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", timeout: 0}\n",
        "wf.yaml:3: steps[0].timeout: 0: a time limit must be more than 0 seconds",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", timeout: 5 days}\n",
        "wf.yaml:3: steps[0].timeout: '5 days': a time limit is seconds (a number) or text like '90s', '10m', '2h'",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + ", timeout: true}\n",
        "wf.yaml:3: steps[0].timeout: a time limit is seconds (a number) or text like '10m', got True",
    ),
    (
        HEAD + "steps:\n  - {id: a, " + PY + "}\n  - {id: a, " + PY + "}\n",
        "wf.yaml:4: steps[1].id: duplicate step id 'a' (also steps[0])",
    ),
]


@pytest.mark.parametrize(("text", "expected"), BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_each_bad_document_gives_its_line_and_message(text, expected):
    issues = issues_of(text)
    if expected.endswith("…"):
        assert any(i.startswith(expected[:-1].rstrip()) for i in issues), issues
    else:
        assert expected in issues, issues


def test_null_means_the_default_where_it_did_before():
    text = HEAD + "vars:\nprofiles: {full: }\ndefault_profile:\nsteps:\n  - id: a\n    command: x\n    timeout:\n"
    text += "    inputs:\n    outputs:\n    matrix:\n"
    spec = parse_workflow(parse_document(text, label="wf.yaml"), file="wf.yaml")
    assert spec.default_profile == "full" and spec.profiles == {"full": {}} and spec.variables == {}
    step = spec.steps[0]
    assert (step.timeout, step.inputs, step.outputs, step.matrix, step.args) == (None, {}, {}, {}, {})


def test_issues_are_sorted_by_line_and_all_reported():
    text = HEAD + (
        "steps:\n"
        "  - id: a\n"  # 3
        "    python: x\n"  # 4: not module:function
        "    matrix: {k: []}\n"  # 5
        "  - {id: a, command: x, params: {}}\n"  # 6: duplicate id, params on a command step
        "vars: {out: 1}\n"  # 7
        "profiles: {q: {zz: 1}}\n"  # 8
        "stepz: 1\n"  # 9
    )
    issues = issues_of(text)
    lines = [int(re.match(r"wf\.yaml:(\d+):", i).group(1)) for i in issues]
    assert lines == sorted(lines) and set(lines) == {4, 5, 6, 7, 8, 9}, issues
    assert len(issues) == 7, issues


def test_the_documented_example_and_the_shipped_workflows_validate():
    docs = (ROOT / "docs" / "workflows.md").read_text(encoding="utf-8")
    example = docs.split("## A complete example", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    assert issues_of(example) == []
    shipped = sorted((ROOT / "workflows").glob("*.yaml"))
    assert len(shipped) >= 4
    for path in shipped:
        spec = load_workflow(path)
        assert spec.steps and spec.name, path


VALUES = [None, 0, -1, 2.5, True, "", "x", "${v}", "a:/b", [], ["x"], [None], [[1]], {}, {"x": 1}, {"1 x": [None]}]


def _places():
    """(key path, document with that place set to a placeholder) for every key of the schema."""
    base = {"schema": schema.SCHEMA, "vars": {"v": 1}, "steps": [{"id": "a", "command": "estimate"}]}
    for key in schema.TOP_KEYS:
        yield key, lambda value, key=key: {**base, key: value}
    for key in schema.STEP_KEYS:
        yield f"steps[0].{key}", lambda value, key=key: {**base, "steps": [{**base["steps"][0], key: value}]}


@pytest.mark.parametrize(("place", "make"), list(_places()), ids=[p for p, _ in _places()])
def test_any_value_anywhere_gives_a_spec_or_file_line_messages(place, make):
    """Every key of the schema, given values of every type: a spec or ``wf.yaml:LINE:`` issues."""
    for value in VALUES:
        text = json.dumps(make(value), indent=1)  # JSON is YAML: one key a line
        for issue in issues_of(text):
            assert re.match(r"wf\.yaml:\d+: ", issue), (place, value, issue)
            assert not re.search(r"\{(value|type|key)\b", issue), (place, value, issue)  # templates filled


def test_combinations_of_bad_steps_never_raise_anything_else():
    keys = ["command", "python", "args", "params", "inputs", "outputs", "timeout"]
    for chosen in itertools.combinations(keys, 3):
        for value in ([1], {"a": None}, "x:y"):
            step = {"id": "s", **dict.fromkeys(chosen, value)}
            for issue in issues_of(json.dumps({"schema": schema.SCHEMA, "steps": [step]})):
                assert issue.startswith("wf.yaml:1: "), issue
