"""The BIDS-PET vocabulary: sidecar keys, units, radionuclides, and the sidecar's reader and writer.

A PET image in BIDS is ``sub-XX_pet.nii[.gz]`` with a JSON sidecar of the same name
(``sub-XX_pet.json``); BIDS 1.10 (``src/schema/rules/sidecars/pet.yaml`` of the specification)
makes these keys REQUIRED, in these units and types:

=================================  ======================================================
key                                type / unit
=================================  ======================================================
Manufacturer, ManufacturersModelName  string
Units                              string (CMIXF; ``"Bq/mL"`` recommended)
TracerName, TracerRadionuclide     string (``"FDG"``, ``"F18"``)
InjectedRadioactivity (+ Units)    number (``"MBq"``)
InjectedMass (+ Units)             number or ``"n/a"`` (FDG)
SpecificRadioactivity (+ Units)    number or ``"n/a"``
ModeOfAdministration               string (``"bolus"``, ``"infusion"``, ``"bolus-infusion"``)
TimeZero                           string ``"hh:mm:ss"``: the clock time all times refer to
ScanStart, InjectionStart          number, s relative to TimeZero
FrameTimesStart, FrameDuration     arrays of numbers, s (start relative to TimeZero)
AcquisitionMode                    string (``"list mode"``)
ImageDecayCorrected                boolean
ImageDecayCorrectionTime           number, s relative to TimeZero
ReconMethodName                    string
ReconMethodParameterLabels/Units/Values  arrays (Units, Values optional if a label is "none")
ReconFilterType, ReconFilterSize   string / number, mm (Size optional if the type is "none")
AttenuationCorrection              string
=================================  ======================================================

gcomreg reads every key of a sidecar and keeps it (unknown keys too, e.g. gcomreg's own
``field_of_view``), interprets the timing keys (into :class:`~gcomreg.timing.FrameTimes`), the
``Units`` and the decay keys, checks their types, and writes every key back. It never invents a
REQUIRED value it was not given: a sidecar written without one gets a warning naming the keys
(:func:`missing_required`), and the BIDS validator reports them. Pure Python and numpy, no
image I/O here besides the sidecar itself.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.io.atomic import atomic_write_text, full_suffix
from gcomreg.timing import FrameTimes

__all__ = [
    "REQUIRED_KEYS",
    "SidecarTiming",
    "UnitInfo",
    "canonical_radionuclide",
    "half_life_s",
    "missing_required",
    "parse_clock",
    "read_pet_sidecar",
    "sidecar_for",
    "sidecar_json",
    "unit_info",
    "write_pet_sidecar",
]

#: The keys BIDS 1.10 makes REQUIRED in a ``*_pet.json`` (conditional ones included; see
#: :func:`missing_required` for the conditions).
REQUIRED_KEYS = (
    "Manufacturer",
    "ManufacturersModelName",
    "Units",
    "TracerName",
    "TracerRadionuclide",
    "InjectedRadioactivity",
    "InjectedRadioactivityUnits",
    "InjectedMass",
    "InjectedMassUnits",
    "SpecificRadioactivity",
    "SpecificRadioactivityUnits",
    "ModeOfAdministration",
    "TimeZero",
    "ScanStart",
    "InjectionStart",
    "FrameTimesStart",
    "FrameDuration",
    "AcquisitionMode",
    "ImageDecayCorrected",
    "ImageDecayCorrectionTime",
    "ReconMethodName",
    "ReconMethodParameterLabels",
    "ReconMethodParameterUnits",
    "ReconMethodParameterValues",
    "ReconFilterType",
    "ReconFilterSize",
    "AttenuationCorrection",
)

#: REQUIRED when ``ModeOfAdministration`` is ``"bolus-infusion"``.
INFUSION_KEYS = ("InfusionRadioactivity", "InfusionStart", "InfusionSpeed", "InfusionSpeedUnits", "InjectedVolume")

#: Keys whose value is a number of seconds relative to TimeZero.
SECONDS_KEYS = ("ScanStart", "InjectionStart", "ImageDecayCorrectionTime", "InjectionEnd", "InfusionStart")

#: Sidecars that are gcomreg's own documents (projections, labels), not image metadata.
GCOMREG_SCHEMA_PREFIX = "gcomreg-"


# ----------------------------------------------------------------------------- units
@dataclass(frozen=True)
class UnitInfo:
    """What a PET ``Units`` value means.

    ``kind``: ``"concentration"`` (activity per volume, Bq/mL and its multiples: a frame is the
    mean over its duration), ``"rate"`` (counts per second, also a mean over the frame),
    ``"counts"`` (a total over the frame: frames add), or ``"suv"`` (g/mL, a mean).
    ``to_bq_per_ml`` is the factor to Bq/mL for concentrations (1 for Bq/mL, 1000 for kBq/mL,
    37 for nCi/mL, ...), else ``None``. ``dicom`` is the DICOM Units (0054,1001) code.
    """

    name: str
    kind: str
    dicom: str
    to_bq_per_ml: float | None = None


_UNITS = (
    UnitInfo("Bq/mL", "concentration", "BQML", 1.0),
    UnitInfo("kBq/mL", "concentration", "BQML", 1e3),
    UnitInfo("MBq/mL", "concentration", "BQML", 1e6),
    UnitInfo("nCi/mL", "concentration", "BQML", 37.0),
    UnitInfo("uCi/mL", "concentration", "BQML", 37e3),
    UnitInfo("mCi/mL", "concentration", "BQML", 37e6),
    UnitInfo("counts", "counts", "CNTS"),
    UnitInfo("counts/s", "rate", "CPS"),
    UnitInfo("propcounts", "counts", "PROPCNTS"),
    UnitInfo("propcounts/s", "rate", "PROPCPS"),
    UnitInfo("g/mL", "suv", "GML"),
)

#: Other spellings met in sidecars, ECAT headers and DICOM (compared case-insensitively).
_UNIT_ALIASES = {
    "bqml": "Bq/mL",
    "bq/cc": "Bq/mL",
    "bq/ml": "Bq/mL",
    "kbq/cc": "kBq/mL",
    "mbq/cc": "MBq/mL",
    "nci/cc": "nCi/mL",
    "uci/cc": "uCi/mL",
    "µci/ml": "uCi/mL",
    "cnts": "counts",
    "cps": "counts/s",
    "ecat counts/sec": "counts/s",
    "counts/sec": "counts/s",
    "propcnts": "propcounts",
    "propcps": "propcounts/s",
    "gml": "g/mL",
    "suv": "g/mL",
    "suvbw": "g/mL",
}

_BY_NAME = {u.name.lower(): u for u in _UNITS}


def unit_info(units: str) -> UnitInfo | None:
    """The meaning of a ``Units`` value (BIDS, ECAT or DICOM spelling), ``None`` if unknown.

    >>> unit_info("Bq/cc").name, unit_info("kBq/mL").to_bq_per_ml, unit_info("PROPCNTS").kind
    ('Bq/mL', 1000.0, 'counts')
    >>> unit_info("furlongs") is None
    True
    """
    key = str(units).strip().lower()
    key = _UNIT_ALIASES.get(key, key).lower()
    return _BY_NAME.get(key)


def known_units_text() -> str:
    return ", ".join(u.name for u in _UNITS)


# ----------------------------------------------------------------------------- radionuclides
#: DICOM codes of the radionuclides above: CID 4020 (PET Radionuclide), SNOMED CT (scheme
#: ``SCT``; the SNOMED-RT codes, scheme ``SRT``, are deprecated), as DCMTK's generated CID 4020.
RADIONUCLIDE_CODES = {
    "C11": ("40565003", "^11^Carbon"),
    "N13": ("21576001", "^13^Nitrogen"),
    "O15": ("129504001", "^15^Oxygen"),
    "F18": ("77004003", "^18^Fluorine"),
    "Cu64": ("3932008", "^64^Copper"),
    "Ga68": ("35337001", "^68^Gallium"),
    "Br76": ("79523006", "^76^Bromine"),
    "Rb82": ("79197006", "^82^Rubidium"),
    "Zr89": ("63360001", "^89^Zirconium"),
    "I124": ("40937006", "^124^Iodine"),
}

#: Half-lives (s) of PET radionuclides (NNDC / Laboratoire National Henri Becquerel values).
HALF_LIFE_S = {
    "F18": 6586.2,
    "C11": 1221.8,
    "N13": 597.9,
    "O15": 122.24,
    "Ga68": 4062.6,
    "Rb82": 76.4,
    "Cu64": 45721.1,
    "Zr89": 282240.0,
    "I124": 360806.4,
    "Br76": 58320.0,
}

_ELEMENTS = {
    "fluorine": "F",
    "carbon": "C",
    "nitrogen": "N",
    "oxygen": "O",
    "gallium": "Ga",
    "rubidium": "Rb",
    "copper": "Cu",
    "zirconium": "Zr",
    "iodine": "I",
    "bromine": "Br",
}


def canonical_radionuclide(text: str) -> str | None:
    """``"F18"`` for ``"F-18"``, ``"18F"``, ``"^18^Fluorine"``, ``"F^18^[^18^Fluorine]"`` (a
    DICOM code meaning seen in GE exports), ``"Fluorine-18"``; ``None`` if not a radionuclide.

    >>> [canonical_radionuclide(s) for s in ("F-18", "^18^Fluorine", "11C", "Ga68", "F^18^[^18^Fluorine]", "water")]
    ['F18', 'F18', 'C11', 'Ga68', 'F18', None]
    """
    for part in re.split(r"[\[\]]", str(text)):
        s = part.replace("^", " ").strip()
        m = re.match(r"^(\d{1,3})\s*-?\s*([A-Za-z]+)$", s)
        if m:
            mass, el = m.group(1), m.group(2)
        else:
            m = re.match(r"^([A-Za-z]+)\s*-?\s*(\d{1,3})$", s)
            if not m:
                continue
            el, mass = m.group(1), m.group(2)
        el = _ELEMENTS.get(el.lower(), el)
        if len(el) <= 2:
            return f"{el[0].upper()}{el[1:].lower()}{int(mass)}"
    return None


def half_life_s(radionuclide: str | None) -> float | None:
    """Half-life (s) of a radionuclide name gcomreg knows (any spelling), else ``None``."""
    if not radionuclide:
        return None
    name = canonical_radionuclide(radionuclide)
    return HALF_LIFE_S.get(name) if name else None


def decay_weighted_offset_s(duration_s: float, half_life: float | None) -> float:
    """When, after a frame's start, the decaying activity equals its mean over the frame (s).

    DICOM's Frame Reference Time (0054,1300) is the frame's start plus this offset:
    ``(1/λ)·ln(λT / (1 − e^(−λT)))`` with ``λ = ln 2 / half-life``; without a half-life (or
    for frames much shorter than it) it is the frame's middle, ``T/2``.

    >>> round(decay_weighted_offset_s(600.0, None), 3), round(decay_weighted_offset_s(600.0, 6586.2), 2)
    (300.0, 298.42)
    """
    if half_life is None or not half_life > 0:
        return 0.5 * duration_s
    x = math.log(2.0) / half_life * duration_s
    if x < 1e-6:
        return 0.5 * duration_s
    return float(math.log(x / -math.expm1(-x)) / (math.log(2.0) / half_life))


# ----------------------------------------------------------------------------- clock times
_CLOCK = re.compile(r"^(?P<h>[01]?\d|2[0-3]):(?P<m>[0-5]\d):(?P<s>[0-5]\d)(?P<f>\.\d+)?$")


def parse_clock(text: str, *, what: str) -> float:
    """Seconds after midnight of a BIDS time ``"hh:mm:ss"`` (fractions accepted on reading).

    >>> parse_clock("10:15:30", what="TimeZero")
    36930.0
    """
    m = _CLOCK.match(str(text).strip())
    if not m:
        raise InputError(f"{what} {text!r} is not a time of day hh:mm:ss")
    return int(m["h"]) * 3600.0 + int(m["m"]) * 60.0 + int(m["s"]) + (float(m["f"]) if m["f"] else 0.0)


def format_clock(seconds: float) -> str:
    """``"hh:mm:ss"`` of seconds after midnight (whole seconds, modulo a day), as BIDS writes it.

    >>> format_clock(36930.4)
    '10:15:30'
    """
    s = math.floor(seconds + 0.5) % 86400
    return f"{s // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


# ----------------------------------------------------------------------------- sidecar
def sidecar_for(path: str | os.PathLike[str]) -> Path:
    """The sidecar of an image: the same name with ``.json`` for every suffix
    (``sub-01_pet.nii.gz`` → ``sub-01_pet.json``)."""
    p = Path(path)
    suffix = full_suffix(p)
    return p.with_name(p.name[: len(p.name) - len(suffix)] + ".json")


@dataclass(frozen=True)
class SidecarTiming:
    """What a sidecar says of a series: ``times`` (``None`` with ``reason`` when it holds none),
    and ``metadata``, every other key as read."""

    times: FrameTimes | None
    metadata: dict[str, Any]
    reason: str = ""


def _number_list(value: Any, key: str, where: Path) -> list[float]:
    items = value if isinstance(value, list) else [value]
    out = []
    for k, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise FileFormatError(f"{where}: {key}[{k}] is {v!r}, not a number of seconds")
        if not math.isfinite(float(v)):
            raise FileFormatError(f"{where}: {key}[{k}] is {v!r}, not a finite number of seconds")
        out.append(float(v))
    return out


def check_metadata(metadata: Mapping[str, Any], *, where: str) -> None:
    """Check the types of the keys gcomreg interprets (``Units``, the decay and time keys):
    a :class:`FileFormatError` naming ``where`` and the key otherwise."""
    if "Units" in metadata:
        u = metadata["Units"]
        if not isinstance(u, str) or unit_info(u) is None:
            raise FileFormatError(
                f"{where}: Units {u!r} is not a unit of PET images gcomreg knows ({known_units_text()}, "
                "or their DICOM and ECAT spellings)"
            )
    if "ImageDecayCorrected" in metadata and not isinstance(metadata["ImageDecayCorrected"], bool):
        raise FileFormatError(
            f"{where}: ImageDecayCorrected is {metadata['ImageDecayCorrected']!r}; it must be true or false"
        )
    for key in SECONDS_KEYS:
        if key in metadata:
            v = metadata[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
                raise FileFormatError(f"{where}: {key} is {v!r}, not a finite number of seconds")
    if "TimeZero" in metadata:
        try:
            parse_clock(metadata["TimeZero"], what="TimeZero")
        except InputError as exc:
            raise FileFormatError(f"{where}: {exc}") from exc


def read_pet_sidecar(path: str | os.PathLike[str], *, n_frames: int, image: str) -> SidecarTiming:
    """The sidecar beside the image ``path`` (:func:`sidecar_for`) for ``n_frames`` frames.

    No sidecar, or a gcomreg document (a ``"schema"`` of gcomreg's: projections, labels):
    ``times=None`` and a reason. Otherwise every key is kept in ``metadata`` except
    ``FrameTimesStart`` / ``FrameDuration``, which become ``times`` (both or neither; one number
    per frame; a scalar is accepted for a single frame). Refused, each with a
    :class:`FileFormatError` naming the sidecar and the key (and frame): JSON that does not parse
    or is not an object, lists of another length than the frames, values that are not finite
    numbers, frames out of time order or overlapping, durations ≤ 0, an unknown ``Units``, and
    the decay and time keys of the wrong type.
    """
    side = sidecar_for(path)
    if not side.is_file():
        return SidecarTiming(None, {}, f"{image} has no sidecar ({side.name}) giving FrameTimesStart and FrameDuration")
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{side}: cannot read the sidecar ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{side}: not valid JSON (line {exc.lineno}: {exc.msg})") from exc
    if not isinstance(doc, dict):
        raise FileFormatError(f"{side}: a sidecar must be a JSON object, got {type(doc).__name__}")
    schema = doc.get("schema")
    if isinstance(schema, str) and schema.startswith(GCOMREG_SCHEMA_PREFIX):
        return SidecarTiming(None, {}, f"{side.name} is a {schema} document, not image metadata with frame times")
    metadata = dict(doc)
    start = metadata.pop("FrameTimesStart", None)
    dur = metadata.pop("FrameDuration", None)
    check_metadata(metadata, where=str(side))
    if start is None and dur is None:
        return SidecarTiming(None, metadata, f"{side.name} has no FrameTimesStart and FrameDuration")
    if start is None or dur is None:
        have, lack = ("FrameDuration", "FrameTimesStart") if start is None else ("FrameTimesStart", "FrameDuration")
        raise FileFormatError(f"{side}: has {have} but no {lack}; frame times need both")
    starts = _number_list(start, "FrameTimesStart", side)
    durs = _number_list(dur, "FrameDuration", side)
    for key, values in (("FrameTimesStart", starts), ("FrameDuration", durs)):
        if len(values) != n_frames:
            raise FileFormatError(f"{side}: {key} has {len(values)} value(s) but {image} has {n_frames} frame(s)")
    try:
        times = FrameTimes.from_lists(starts, durs)
    except InputError as exc:
        raise FileFormatError(f"{side}: {exc}") from exc
    return SidecarTiming(times, metadata)


def missing_required(sidecar: Mapping[str, Any]) -> list[str]:
    """The BIDS REQUIRED keys a ``*_pet.json`` lacks, with BIDS's conditions: the recon
    parameter units and values are optional when a label is ``"none"``, the filter size when
    the filter type is ``"none"``; the infusion keys are required for ``"bolus-infusion"``."""
    need = list(REQUIRED_KEYS)
    labels = sidecar.get("ReconMethodParameterLabels")
    if isinstance(labels, list) and any(str(v).lower() == "none" for v in labels):
        need = [k for k in need if k not in ("ReconMethodParameterUnits", "ReconMethodParameterValues")]
    if str(sidecar.get("ReconFilterType", "")).lower() == "none":
        need.remove("ReconFilterSize")
    if sidecar.get("ModeOfAdministration") == "bolus-infusion":
        need.extend(INFUSION_KEYS)
    return [k for k in need if k not in sidecar]


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def sidecar_json(metadata: Mapping[str, Any], times: FrameTimes | None) -> dict[str, Any]:
    """The sidecar object: ``metadata`` (every key as given) with ``FrameTimesStart`` and
    ``FrameDuration`` from ``times`` (s, as floats; ``times`` wins over any such key in
    ``metadata``)."""
    out = {k: _json_safe(v) for k, v in metadata.items() if k not in ("FrameTimesStart", "FrameDuration")}
    if times is not None:
        out["FrameTimesStart"] = [float(v) for v in times.start_s]
        out["FrameDuration"] = [float(v) for v in times.duration_s]
    return out


def write_pet_sidecar(
    image: str | os.PathLike[str],
    metadata: Mapping[str, Any],
    times: FrameTimes | None,
    *,
    warn_missing: bool = True,
) -> Path:
    """Write the sidecar of ``image`` (atomically; inside an output transaction it is renamed
    with the image). With ``warn_missing``, a :class:`MethodWarning` names the BIDS REQUIRED
    keys it lacks (gcomreg does not invent them)."""
    check_metadata(metadata, where="the image metadata")
    doc = sidecar_json(metadata, times)
    try:
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise InputError(f"the metadata of {Path(image).name} cannot be written as JSON ({exc})") from exc
    side = sidecar_for(image)
    if warn_missing:
        missing = missing_required(doc)
        if missing:
            warnings.warn(
                f"{side.name}: BIDS-PET requires {', '.join(missing)}, which gcomreg was not given; "
                "the sidecar is written without them (add them for a valid BIDS dataset)",
                MethodWarning,
                stacklevel=3,
            )
    atomic_write_text(side, text)
    return side
