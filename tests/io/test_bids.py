"""The checks PET users run on what gcomreg writes: a small BIDS dataset written by
gcomreg.io.dynamic is indexed by pybids and passes the BIDS validator (the ``bids-validator`` npm
package, installed into .tools/node/ by scripts/install-system-tools.sh)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gcomreg.io.bidspet import missing_required
from gcomreg.io.dynamic import DynamicSeries, read_dynamic, write_dynamic
from tests.helpers.frames import BIDS_REQUIRED, frames, times
from tests.helpers.pet_dicom import pt_series, save_series, stored_frames

ROOT = Path(__file__).resolve().parents[2]
PROJECT_VALIDATOR = ROOT / ".tools" / "node" / "node_modules" / ".bin" / "bids-validator"


def bids_validator() -> str:
    """The project's own validator (scripts/install-system-tools.sh), else one on the PATH; skip
    without one, unless GCOMREG_REQUIRE_TOOLS is set (CI), where a missing tool fails."""
    if PROJECT_VALIDATOR.exists():
        return str(PROJECT_VALIDATOR)
    found = shutil.which("bids-validator")
    if found is None:
        if os.environ.get("GCOMREG_REQUIRE_TOOLS"):
            pytest.fail("bids-validator is required (GCOMREG_REQUIRE_TOOLS is set) but not installed")
        pytest.skip("bids-validator not installed (scripts/install-system-tools.sh installs it)")
    return found


def write_dataset(root: Path) -> dict[str, DynamicSeries]:
    """sub-01 from a series built in memory; sub-02 from a dynamic PET DICOM series, its
    metadata completed with what the lab knows (the keys no scanner records)."""
    root.mkdir(parents=True)
    (root / "dataset_description.json").write_text(
        json.dumps({"Name": "gcomreg dynamic PET test", "BIDSVersion": "1.9.0", "DatasetType": "raw"})
    )
    (root / "README").write_text("Two dynamic PET scans of a phantom, written by gcomreg's test suite.\n" * 4)
    (root / "participants.tsv").write_text("participant_id\nsub-01\nsub-02\n")
    one = DynamicSeries(frames(5), times(5), BIDS_REQUIRED)
    write_dynamic(root / "sub-01" / "pet" / "sub-01_pet.nii.gz", one)
    save_series(pt_series(stored_frames(3), [0.0, 30.0, 90.0], [30.0, 60.0, 120.0]), root.parent / "dicom")
    scan = read_dynamic(root.parent / "dicom")
    lab = {k: v for k, v in BIDS_REQUIRED.items() if k not in scan.metadata}
    two = DynamicSeries(scan.volumes, scan.times, {**scan.metadata, **lab})
    write_dynamic(root / "sub-02" / "pet" / "sub-02_pet.nii.gz", two)
    return {"01": one, "02": two}


@pytest.mark.slow
def test_pybids_indexes_the_dataset_and_reads_the_frame_times(tmp_path: Path) -> None:
    bids = pytest.importorskip("bids")  # the test extra installs pybids; CI has it
    written = write_dataset(tmp_path / "ds")
    layout = bids.BIDSLayout(str(tmp_path / "ds"), validate=True)
    assert layout.get_subjects() == ["01", "02"]
    for sub, series in written.items():
        (image,) = layout.get(subject=sub, suffix="pet", extension=".nii.gz")
        meta = image.get_metadata()
        np.testing.assert_array_equal(meta["FrameTimesStart"], series.times.start_s)
        np.testing.assert_array_equal(meta["FrameDuration"], series.times.duration_s)
        assert meta["Units"] == "Bq/mL" and meta["TracerRadionuclide"] == "F18"
        assert image.get_image().shape[3] == len(series)
    assert missing_required(layout.get_metadata(str(tmp_path / "ds/sub-02/pet/sub-02_pet.nii.gz"))) == []


def _validate(root: Path) -> tuple[int, dict]:
    res = subprocess.run(
        [bids_validator(), str(root), "--json"], capture_output=True, text=True, timeout=300, check=False
    )
    return res.returncode, json.loads(res.stdout)


@pytest.mark.slow
def test_the_bids_validator_passes_the_dataset(tmp_path: Path) -> None:
    write_dataset(tmp_path / "ds")
    code, report = _validate(tmp_path / "ds")
    errors = [f"{e['key']}: {e['reason']}" for e in report["issues"]["errors"]]
    assert code == 0 and errors == [], "\n".join(errors)
    assert report["summary"]["modalities"] == ["PET"] or "PET" in str(report["summary"]["modalities"])
    # and the check can fail: without a REQUIRED key the validator says so
    side = tmp_path / "ds" / "sub-01" / "pet" / "sub-01_pet.json"
    doc = json.loads(side.read_text())
    del doc["TracerName"]
    side.write_text(json.dumps(doc))
    code, report = _validate(tmp_path / "ds")
    assert code != 0 and "PET_JSON_KEY_REQUIRED" in {e["key"] for e in report["issues"]["errors"]}
