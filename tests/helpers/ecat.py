"""ECAT 7 image files written by hand (big-endian, 512-byte blocks) with nibabel's header layouts,
for the ECAT reader's tests: a main header (block 1), one matrix directory (block 2), then per
frame a subheader block followed by its int16 data blocks (x fastest)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from nibabel.ecat import hdr_dtype, subhdr_dtype

BLOCK = 512


def write_ecat7(
    path: Path,
    frames: list[np.ndarray],
    starts_ms: list[int],
    durations_ms: list[int],
    *,
    scale: float = 0.25,
    calibration: float = 1.0,
    data_units: bytes = b"Bq/cc",
    isotope: bytes = b"F-18",
    tracer: bytes = b"FDG",
    scan_start: int = 1_700_000_000,
    dose_start: int = 1_700_000_000 - 60,
    decay: float = 1.05,
    pixel_cm: float = 0.2,
    plane_cm: float = 0.3,
    frame_ids: list[int] | None = None,
    patient_orientation: int = 8,
) -> Path:
    """Frames ``(x, y, z)`` stored as int16 ``round(value / (scale · calibration))``;
    ``patient_orientation`` 8 (unknown) makes nibabel return them unflipped."""
    n = len(frames)
    assert n <= 31, "one directory block holds 31 matrices"
    big_hdr = hdr_dtype.newbyteorder(">")
    big_sub = subhdr_dtype.newbyteorder(">")
    hdr = np.zeros((), dtype=big_hdr)
    hdr["magic_number"] = b"MATRIX72v"
    hdr["sw_version"] = 74
    hdr["system_type"] = 962
    hdr["file_type"] = 7
    hdr["scan_start_time"] = scan_start
    hdr["dose_start_time"] = dose_start
    hdr["isotope_name"] = isotope
    hdr["isotope_halflife"] = 6586.2
    hdr["radiopharmaceutical"] = tracer
    hdr["ecat_calibration_factor"] = calibration
    hdr["calibration_unitS"] = 1
    hdr["data_units"] = data_units
    hdr["facility_name"] = b"TEST PET"
    hdr["num_planes"] = frames[0].shape[2]
    hdr["num_frames"] = n
    hdr["num_gates"] = 1
    hdr["patient_orientation"] = patient_orientation
    hdr["plane_separation"] = plane_cm
    blocks = [hdr.tobytes().ljust(BLOCK, b"\0")]
    directory = np.zeros((32, 4), dtype=">i4")
    directory[0] = [31 - n, 2, 0, n]
    body: list[bytes] = []
    next_block = 3  # 1-based: 1 main header, 2 directory
    ids = frame_ids or [16842753 + k for k in range(n)]
    for k, frame in enumerate(frames):
        raw = np.round(frame / (scale * calibration)).astype(">i2")
        data = raw.tobytes(order="F")
        n_data = -(-len(data) // BLOCK)
        sub = np.zeros((), dtype=big_sub)
        sub["data_type"] = 6
        sub["num_dimensions"] = 3
        sub["x_dimension"], sub["y_dimension"], sub["z_dimension"] = frame.shape
        sub["scale_factor"] = scale
        sub["image_min"], sub["image_max"] = int(raw.min()), int(raw.max())
        sub["x_pixel_size"] = sub["y_pixel_size"] = pixel_cm
        sub["z_pixel_size"] = plane_cm
        sub["frame_start_time"] = starts_ms[k]
        sub["frame_duration"] = durations_ms[k]
        sub["decay_corr_fctr"] = decay
        directory[k + 1] = [ids[k], next_block, next_block + n_data, 1]
        body.append(sub.tobytes().ljust(BLOCK, b"\0"))
        body.append(data.ljust(n_data * BLOCK, b"\0"))
        next_block += 1 + n_data
    blocks.append(directory.tobytes())
    path.write_bytes(b"".join(blocks + body))
    return path
