"""The layering of docs/architecture.md, read from the source: no import cycles, imports point down,
and no stage imports a later one (simulate → recon → estimate → compensate, over the foundation).

The import graph is built from every ``import`` statement of every module in gcomreg (also those
inside functions: a lazy import that closes a circle is still a circle), so the rules hold for the
code as written, not only for what one test run happens to import.
"""

from __future__ import annotations

import ast
import graphlib
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gcomreg"

#: Sub-packages above the cores, with what each must not import (docs/architecture.md).
UPPER = ("io", "report", "studies", "workflow", "cli")
#: Third-party packages only the layer named may import.
ONLY_IN = {
    "click": ("cli",),
    "rich": ("cli",),
    "yaml": ("workflow",),
    "jsonschema": ("workflow",),
    "pydicom": ("io",),
    "nibabel": ("io", "volume"),
    "matplotlib": ("report",),
    "dask": ("workflow",),
    "distributed": ("workflow",),
    "threadpoolctl": ("_helpers",),
}
#: The numerical stages in pipeline order (sub-packages of gcomreg); the other core modules
#: (motion, volume, resample, system, _helpers, ...) are the foundation below all of them.
STAGES = ("simulate", "recon", "estimate", "compensate")
_UPPER_LAYERS = {"io", "report", "studies", "workflow", "cli"}
FORBIDDEN = {
    "foundation": _UPPER_LAYERS | set(STAGES),
    **{stage: _UPPER_LAYERS | set(STAGES[i + 1 :]) for i, stage in enumerate(STAGES)},
    "io": {"studies", "workflow", "cli"},
    "report": {"io", "studies", "workflow", "cli"},
    "studies": {"workflow", "cli"},
    "workflow": {"cli"},
    "cli": set(),
}


def _modules() -> dict[str, Path]:
    mods = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _imports(mods: dict[str, Path]) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(module → gcomreg modules it imports, module → top-level third-party names it imports)."""

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    inner: dict[str, set[str]] = defaultdict(set)
    outer: dict[str, set[str]] = defaultdict(set)
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                names = [base] + [f"{base}.{a.name}" for a in node.names]  # a name may be a submodule
            else:
                continue
            for name in names:
                if name.split(".")[0] == "gcomreg":
                    target = resolve(name)
                    if target and target != mod:
                        inner[mod].add(target)
                else:
                    outer[mod].add(name.split(".")[0])
    return inner, outer


def _layer(mod: str) -> str:
    """The layer above the cores (io, report, ...), the core stage (simulate, ...), or foundation."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in (*UPPER, *STAGES) else "foundation"


def _cycle(inner: dict[str, set[str]]) -> list[str]:
    try:
        graphlib.TopologicalSorter(inner).prepare()
    except graphlib.CycleError as e:
        return list(e.args[1])
    return []


def _layer_violations(inner: dict[str, set[str]]) -> list[str]:
    return [
        f"{m} ({_layer(m)}) imports {t} ({_layer(t)})"
        for m in sorted(inner)
        for t in sorted(inner[m])
        if _layer(t) in FORBIDDEN[_layer(m)]
    ]


def _third_party_violations(outer: dict[str, set[str]]) -> list[str]:
    bad = []
    for m in sorted(outer):
        parts = m.split(".")
        where = {parts[1] if len(parts) > 1 else "", _layer(m)}
        for name, allowed in ONLY_IN.items():
            if name in outer[m] and not where & set(allowed):
                bad.append(f"{m} imports {name} (only {', '.join(allowed)} may)")
    return bad


@dataclass(frozen=True)
class Graph:
    """The package's modules and what each imports (built once per test session, not at collection)."""

    mods: dict[str, Path]
    inner: dict[str, set[str]]
    outer: dict[str, set[str]]


@pytest.fixture(scope="module")
def graph() -> Graph:
    mods = _modules()
    return Graph(mods, *_imports(mods))


def test_the_graph_sees_the_package(graph):
    # Guards the test itself: a parser that found nothing would pass every rule below.
    assert {"gcomreg.motion", "gcomreg.io.nifti", "gcomreg.cli.main", "gcomreg.workflow.graph"} <= set(graph.mods)
    assert "gcomreg.motion" in graph.inner["gcomreg.estimate.gcom"]
    assert "gcomreg.io.dicom.pet" in graph.inner["gcomreg.io.dicom.writing"]
    assert "click" in graph.outer["gcomreg.cli.main"]


def test_no_module_imports_in_a_circle(graph):
    cycle = _cycle({m: graph.inner.get(m, set()) for m in graph.mods})
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_imports_point_down_the_layers(graph):
    bad = _layer_violations(graph.inner)
    assert not bad, "\n".join(bad)


def test_third_party_packages_stay_in_their_layer(graph):
    bad = _third_party_violations(graph.outer)
    assert not bad, "\n".join(bad)


def test_the_rules_catch_what_they_are_for():
    # A made-up core that reads NIfTI through io and uses click, and two modules in a circle.
    inner = {"gcomreg.recon.osem": {"gcomreg.io.nifti"}, "gcomreg.io.nifti": {"gcomreg.volume"}}
    assert _layer_violations(inner) == ["gcomreg.recon.osem (recon) imports gcomreg.io.nifti (io)"]
    # A stage that imports a later one, and the foundation importing a stage.
    inner = {"gcomreg.recon.osem": {"gcomreg.compensate.summation"}, "gcomreg.resample": {"gcomreg.recon.osem"}}
    assert _layer_violations(inner) == [
        "gcomreg.recon.osem (recon) imports gcomreg.compensate.summation (compensate)",
        "gcomreg.resample (foundation) imports gcomreg.recon.osem (recon)",
    ]
    assert _third_party_violations({"gcomreg.recon.osem": {"click", "numpy"}}) == [
        "gcomreg.recon.osem imports click (only cli may)"
    ]
    assert _cycle({"gcomreg.io.a": {"gcomreg.io.b"}, "gcomreg.io.b": {"gcomreg.io.a"}})


def test_benchmarks_and_examples_import_only_names_gcomreg_has(graph):
    # They are not collected by pytest, so a name moved out of a module breaks them silently
    # (bench_estimate.py once imported ras_to_lps from gcomreg.motion after it moved to io.lps).
    import importlib

    root = PACKAGE.parent
    missing = []
    for path in sorted([*root.glob("benchmarks/*.py"), *root.glob("examples/**/*.py")]):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "gcomreg":
                module = importlib.import_module(node.module)
                missing += [
                    f"{path.relative_to(root)}: {node.module}.{a.name}"
                    for a in node.names
                    if not hasattr(module, a.name) and f"{node.module}.{a.name}" not in graph.mods
                ]
    assert not missing, "\n".join(missing)
