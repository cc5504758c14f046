"""The examples run and say what they should: the five stage scripts (simulate → reconstruct →
estimate → compensate → compare) in process, as a user runs them, and the chaining that lets the
last one run the whole pipeline."""

from __future__ import annotations

import runpy
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
STAGES = ("simulate_acquisition", "reconstruct", "estimate_motion", "compensate", "compare")


def _main(stage: str) -> dict[str, Any]:
    """Run ``examples/<stage>.py`` as ``python examples/<stage>.py`` would; its ``RESULT``."""
    return runpy.run_path(str(EXAMPLES / f"{stage}.py"), run_name="__main__")["RESULT"]


@pytest.fixture
def examples_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    # A script's own folder is on sys.path when Python runs it: the stages import each other.
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setenv("GCOMREG_EXAMPLES_DIR", str(tmp_path))
    yield tmp_path
    for stage in STAGES:
        sys.modules.pop(stage, None)


@pytest.mark.slow  # the pipeline on a 32³ grid: several seconds
def test_the_stage_scripts_run_in_order_and_chain(examples_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    counts = _main("simulate_acquisition")
    assert set(counts) == {"config1", "config2"}
    assert all(abs(c / 3e5 - 1) < 0.01 for c in counts.values())  # Poisson around the requested counts
    assert "30 views of 32x32 bins" in capsys.readouterr().out

    totals = _main("reconstruct")
    assert all(t > 0 for t in totals.values())
    assert "4 iterations x 6 subsets, attenuation corrected" in capsys.readouterr().out
    assert (examples_dir / "config2_recon.nii.gz").exists()

    errors = _main("estimate_motion")
    refined = errors["GCOM points + refinement"]
    assert refined["rotation_deg"] < 2.0 and refined["displacement_mm"] < 2.0
    assert "gcom+refine" in capsys.readouterr().out
    assert (examples_dir / "motion.json").exists()

    sums = _main("compensate")
    assert sums["compensated"] == pytest.approx(sums["uncompensated"], rel=0.02)  # moving keeps the counts

    relative = _main("compare")
    assert relative["compensated"] < 0.5 * relative["uncompensated"]
    assert "relative RMSD" in capsys.readouterr().out

    # The last stage alone runs the stages whose outputs are missing (here 3 and 4).
    for name in ("motion.json", "sum_compensated.nii.gz", "sum_uncompensated.nii.gz"):
        (examples_dir / name).unlink()
    again = _main("compare")
    assert again == pytest.approx(relative)
    out = capsys.readouterr().out
    assert "gcom+refine" in out and "compensated sum" in out
