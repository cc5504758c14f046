"""The Python API shows itself: signatures with every default, settings objects with documented
fields, numpydoc ``Parameters`` / ``Returns`` sections, and the CLI building the same settings."""

from __future__ import annotations

import dataclasses
import inspect
import pydoc
import re
from typing import Any

import click
import pytest
from click.testing import CliRunner

from gcomreg.cli import options
from gcomreg.errors import InputError
from gcomreg.estimate import DEFAULT_ESTIMATION, EstimationSettings, estimate_motion
from gcomreg.estimate.projections import estimate_projection_motion
from gcomreg.estimate.realign import realign
from gcomreg.recon.osem import DEFAULT_OSEM, OsemSettings, reconstruct, reconstruct_motion
from gcomreg.simulate.acquisition import simulate_acquisition

#: Each public front door and the number of leading data parameters (positional, no default).
FRONT_DOORS = [
    (reconstruct, 1),
    (reconstruct_motion, 2),
    (estimate_motion, 2),
    (realign, 3),
    (simulate_acquisition, 2),
]
SETTINGS = [OsemSettings, EstimationSettings]


def _section(doc: str, title: str) -> str:
    """The body of a numpydoc section (up to the next underlined title or the end)."""
    m = re.search(rf"^\s*{title}\n\s*-{{{len(title)}}}\n(.*?)(?=^\s*\w[\w ]*\n\s*-{{3,}}\n|\Z)", doc, re.M | re.S)
    assert m, f"no {title} section"
    return m.group(1)


def _entries(section: str) -> set[str]:
    """Parameter names of a numpydoc section: ``name : type`` lines, ``a, b : type`` for several."""
    names: set[str] = set()
    for line in section.splitlines():
        m = re.match(r"^\s*([\w, ]+?) : \S", line)
        if m:
            names.update(n.strip() for n in m.group(1).split(","))
    return names


@pytest.mark.parametrize(("func", "n_data"), FRONT_DOORS, ids=lambda v: getattr(v, "__name__", str(v)))
def test_front_door_keywords_are_keyword_only_with_a_default(func: Any, n_data: int) -> None:
    params = list(inspect.signature(func).parameters.values())
    kinds = {p.kind for p in params}
    assert inspect.Parameter.VAR_KEYWORD not in kinds and inspect.Parameter.VAR_POSITIONAL not in kinds
    data, rest = params[:n_data], params[n_data:]
    assert all(p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD and p.default is p.empty for p in data)
    assert rest, "a front door has settings after its data"
    for p in rest:
        assert p.kind is inspect.Parameter.KEYWORD_ONLY, f"{func.__name__}({p.name}) is not keyword-only"
        assert p.default is not p.empty, f"{func.__name__}({p.name}) has no default"
    # help() shows each of them with its default
    text = pydoc.render_doc(func, renderer=pydoc.plaintext)
    for p in rest:
        assert str(p) in text and " = " in str(p), str(p)


@pytest.mark.parametrize(("func", "n_data"), FRONT_DOORS, ids=lambda v: getattr(v, "__name__", str(v)))
def test_front_door_docstrings_have_parameters_and_returns(func: Any, n_data: int) -> None:
    doc = inspect.getdoc(func) or ""
    documented = _entries(_section(doc, "Parameters"))
    assert set(inspect.signature(func).parameters) <= documented, set(inspect.signature(func).parameters) - documented
    assert _section(doc, "Returns").strip()


@pytest.mark.parametrize("cls", SETTINGS, ids=lambda c: c.__name__)
def test_settings_are_frozen_with_every_field_defaulted_and_documented(cls: Any) -> None:
    fields = dataclasses.fields(cls)
    assert all(f.default is not dataclasses.MISSING for f in fields)
    documented = _entries(_section(inspect.getdoc(cls) or "", "Parameters"))
    assert {f.name for f in fields} == documented
    s = cls()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.__setattr__(fields[0].name, getattr(s, fields[0].name))
    # the default that help() shows names every field
    assert all(f"{f.name}=" in repr(s) for f in fields)
    assert hash(s) == hash(cls())


def test_the_front_doors_default_to_the_settings_defaults() -> None:
    assert DEFAULT_OSEM == OsemSettings() and DEFAULT_ESTIMATION == EstimationSettings()
    for func in (reconstruct, reconstruct_motion, realign, estimate_projection_motion):
        assert inspect.signature(func).parameters["osem"].default == OsemSettings()
    for func in (estimate_motion, realign):
        assert inspect.signature(func).parameters["estimation"].default == EstimationSettings()


@pytest.mark.parametrize(
    ("cls", "bad", "match"),
    [
        (OsemSettings, {"iterations": 0}, "iteration"),
        (OsemSettings, {"subsets": 0}, "subset"),
        (OsemSettings, {"scatter": "magic"}, "scatter"),
        (OsemSettings, {"dew_k": -1.0}, "DEW"),
        (OsemSettings, {"postfilter_fwhm_mm": -2.0}, "post-filter"),
        (EstimationSettings, {"method": "icp"}, "unknown method"),
        (EstimationSettings, {"points": "some"}, "points"),
        (EstimationSettings, {"n_powers": 2}, "three powers"),
        (EstimationSettings, {"refine_sigma_vox": -1.0}, "presmoothing"),
    ],
)
def test_settings_refuse_bad_values_when_made(cls: Any, bad: dict[str, Any], match: str) -> None:
    with pytest.raises(InputError, match=match):
        cls(**bad)


def test_estimation_settings_keep_the_widths_as_a_tuple() -> None:
    s = EstimationSettings(sigmas_vox=[0, 1.5])  # type: ignore[arg-type]
    assert s.sigmas_vox == (0.0, 1.5) and hash(s)
    assert EstimationSettings(method="pa", refine=True).label == "pa+refine"


# ------------------------------------------------------------------ the CLI builds the same objects
def _received(decorator: Any, argv: list[str]) -> dict[str, Any]:
    got: dict[str, Any] = {}

    @click.command()
    @decorator
    def cmd(**kwargs: Any) -> None:
        got.update(kwargs)

    result = CliRunner().invoke(cmd, argv, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return got


def test_the_recon_options_build_osem_settings_with_the_core_defaults() -> None:
    got = _received(options.recon_options(), [])
    assert got["osem"] == OsemSettings() and got["attenuation_correction"] is True
    argv = "--iterations 3 --subsets 5 --no-resolution-model --scatter dew --dew-k 0.4 --no-ac".split()
    got = _received(options.recon_options(), argv)
    assert got["osem"] == OsemSettings(iterations=3, subsets=5, resolution_model=False, scatter="dew", dew_k=0.4)
    assert got["attenuation_correction"] is False
    assert set(_received(options.recon_options(ac=False, scatter=False), [])) == {"osem"}


@pytest.mark.parametrize("refine_default", [False, True])
def test_the_estimation_options_build_estimation_settings_with_the_core_defaults(refine_default: bool) -> None:
    got = _received(options.estimation_options(refine_default=refine_default), [])
    assert got == {"estimation": EstimationSettings(refine=refine_default)}
    got = _received(
        options.estimation_options(refine_default=refine_default),
        ["--method", "pa", "--refine", "--refine-sigma", "2", "--powers", "6", "--sigmas", "0,1"],
    )
    assert got["estimation"] == EstimationSettings(
        method="pa", refine=True, refine_sigma_vox=2.0, n_powers=6, sigmas_vox=(0.0, 1.0)
    )
