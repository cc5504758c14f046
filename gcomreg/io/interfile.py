"""Interfile: SIMIND projections (``.h00`` + ``.a00``), STIR projections (``.hs`` + ``.s``),
STIR images (``.hv`` + ``.v``) and SIMIND density/source maps (``.hct``/``.ict`` and alike).

Which document each mapping follows (details and tables: docs/formats.md, "Interfile"):

* Key syntax (``key := value``, ``!`` marks a required key, ``;`` a comment): Interfile 3.3
  (Todd-Pokropek et al. 1992), as SIMIND, STIR and PyTomography read it. SIMIND puts some values
  in comment lines (``;energy window lower level``, ``;# SIMIND: Photon Energy``, ``;#Radius`` in
  V7), so comment lines are parsed too, with lower priority than plain keys.
* SIMIND projections: the keys and their meaning as PyTomography 3.4.0 reads them
  (``pytomography/io/SPECT/simind.py``): ``matrix size [1]`` (transaxial bins) and ``[2]``
  (axial rows), ``scaling factor (mm/pixel) [1]/[2]``, ``number of projections``,
  ``extent of rotation``, ``start angle``, ``direction of rotation``, ``Radius`` (mm from
  ``program version`` V8 on, cm before), a per-view ``.cor`` orbit file in cm for non-circular
  orbits, one energy window per file (``energy window lower/upper level``, keV). Data: views ×
  rows × columns, columns fastest, the first row at the top (+z).
* STIR projections: ``InterfilePDFSHeaderSPECT.cxx`` (STIR 5/6): the same size keys, ``start
  angle``, ``direction of rotation`` (CW: decreasing angle), ``extent of rotation`` (required),
  ``orbit := circular`` with ``radius`` or ``non-circular`` with ``radii := {r1, ..., rN}``
  (mm); storage order Segment_View_AxialPos_TangPos.
* STIR images: STIR's Interfile image keys (``InterfileHeader.cxx``): ``matrix size [1..3]``
  (x, y, z; x fastest), ``scaling factor (mm/pixel) [1..3]``, ``first pixel offset (mm)
  [1..3]``. gcomreg also writes its affine as a comment key so that its own files read back
  exactly, oblique grids included.

Mapping onto gcomreg's SPECT geometry (docs/conventions.md): for SIMIND, PyTomography's own
geometry (checked against gcomreg's projector with point sources, tests/io/test_interfile.py)
has view angle β = gcomreg's θ, object axes x = patient left, y = posterior, and projection bin
``r = −u``; so SIMIND view ``k`` is at ``θ_k = −start + kΔ`` (CCW) or ``start − kΔ`` (CW),
``Δ = extent / N`` (as PyTomography computes it), and gcomreg's ``proj[k, a, b]`` is the stored
``data[k, n_v − 1 − b, n_u − 1 − a]``. For STIR ``.hs`` the angle is STIR's
``start + kΔ`` (CCW) or ``start − kΔ`` (CW) taken as θ, tangential bins along u and axial
positions along +z (by the documents; STIR itself is not run here).
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import (
    AcquisitionGeometry,
    Collimator,
    EnergyWindow,
    ProjectionData,
    check_counts,
    check_number,
    check_numbers,
)
from gcomreg.io.atomic import atomic_path, atomic_write_text
from gcomreg.io.lps import lps_ras
from gcomreg.volume import Volume

__all__ = [
    "PROJECTION_SUFFIXES",
    "VOLUME_SUFFIXES",
    "InterfileHeader",
    "companion_files",
    "is_interfile_path",
    "is_interfile_projection_path",
    "read_interfile_header",
    "read_interfile_projections",
    "read_interfile_volume",
    "simind_window_files",
    "write_simind_projections",
    "write_stir_projections",
    "write_stir_volume",
]

#: Header suffixes of projection data (SIMIND, STIR) and of volumes (STIR images, SIMIND maps).
PROJECTION_SUFFIXES = (".h00", ".hs")
VOLUME_SUFFIXES = (".hv", ".hct")
_DATA_SUFFIX = {".h00": ".a00", ".hs": ".s", ".hv": ".v", ".hct": ".ict"}


# --------------------------------------------------------------------------- header parsing
def _norm_key(key: str) -> str:
    k = key.strip().lstrip("!;# ").strip().lower()
    k = re.sub(r"\s+", " ", k)
    k = re.sub(r"\s*\[\s*(\d+)\s*\]", r" [\1]", k)  # "level[1]" and "level [1]" alike
    return k.replace("simind: ", "")


@dataclass(frozen=True)
class InterfileHeader:
    """Parsed ``key := value`` pairs (keys normalised: lower case, no ``!``/``;``/``#``, single
    spaces, ``[n]`` with one space before). Plain keys win over keys in comment lines."""

    path: Path
    keys: dict[str, str]
    spelled: dict[str, str] = field(default_factory=dict)  # normalised key → as the file writes it
    encoding: str = "utf-8"  # how the text was decoded: "utf-8" or "latin-1" (decode_header)

    def get(self, key: str, default: str | None = None) -> str | None:
        return self.keys.get(_norm_key(key), default)

    def require(self, key: str) -> str:
        v = self.get(key)
        if v is None or v.strip() == "":
            raise FileFormatError(f"{self.path}: Interfile key {key!r} is missing")
        return v.strip()

    def number(self, key: str, default: float | None = None) -> float:
        v = self.get(key)
        if v is None or v.strip() == "":
            if default is None:
                raise FileFormatError(f"{self.path}: Interfile key {key!r} is missing")
            return default
        try:
            return float(v.split()[0].rstrip(","))
        except (ValueError, IndexError) as exc:
            raise FileFormatError(f"{self.path}: {key!r} := {v!r} is not a number") from exc

    def integer(self, key: str, default: int | None = None) -> int:
        value = self.number(key, None if default is None else float(default))
        if not math.isfinite(value) or value != int(value):
            raise FileFormatError(f"{self.path}: {key!r} := {self.get(key)} must be a whole number")
        return int(value)

    def where(self, key: str) -> str:
        """How a message names this header's key: ``"path: 'key'"``, the key as the file spells it."""
        return f"{self.path}: {self.spelled.get(_norm_key(key), key)!r}"

    def checked(self, key: str, quantity: str, default: float | None = None) -> float:
        """A number checked against its physical range (:data:`gcomreg.geometry.LIMITS`); the
        message names the file and the key."""
        return _checked(self.number(key, default), quantity, self.where(key))

    def floats(self, key: str) -> list[float] | None:
        """A list value: ``{a, b, c}`` or ``a,b,c`` or ``a b c``."""
        v = self.get(key)
        if v is None or not v.strip():
            return None
        try:
            return [float(t) for t in re.split(r"[,\s]+", v.strip().strip("{}").strip()) if t]
        except ValueError as exc:
            raise FileFormatError(f"{self.path}: {key!r} is not a list of numbers") from exc


def _checked(value: float, quantity: str, where: str) -> float:
    try:
        return check_number(value, quantity, where=where)
    except InputError as exc:
        raise FileFormatError(str(exc)) from exc


def parse_interfile(text: str, *, path: Path, encoding: str = "utf-8") -> InterfileHeader:
    lines = text.splitlines()
    if not any(_norm_key(line.partition(":=")[0]) == "interfile" for line in lines[:20] if ":=" in line):
        raise FileFormatError(f"{path}: not an Interfile header (no '!INTERFILE :=' line)")
    plain: dict[str, str] = {}
    comment: dict[str, str] = {}
    spelled: dict[str, str] = {}
    for line in lines:
        if ":=" not in line:
            continue
        raw_key, _, value = line.partition(":=")
        key = _norm_key(raw_key)
        if not key:
            continue
        target = comment if raw_key.lstrip().startswith(";") else plain
        if key not in target:
            target[key] = value.strip()
            if target is plain or key not in spelled:
                spelled[key] = " ".join(raw_key.strip().lstrip("!;# ").split())
    return InterfileHeader(path=path, keys={**comment, **plain}, spelled=spelled, encoding=encoding)


#: An Interfile header is text of a few kB; a "header" above this size is another file.
MAX_HEADER_BYTES = 1 << 24


def decode_header(raw: bytes, *, path: Path) -> tuple[str, str]:
    """The text of a header and its encoding: UTF-8 (what gcomreg writes; a byte-order mark is
    dropped), else Latin-1 (ISO 8859-1, what older tools write for names such as ``Müller``), with a
    :class:`~gcomreg.errors.MethodWarning` saying so. Pure ASCII is the same in both."""
    try:
        return raw.decode("utf-8-sig"), "utf-8"
    except UnicodeDecodeError as exc:
        warnings.warn(
            f"{path}: the header is not UTF-8 (byte {exc.start}); read as Latin-1 (ISO 8859-1), "
            "as older tools write it. Check names with accents; gcomreg writes UTF-8",
            MethodWarning,
            stacklevel=3,
        )
        return raw.decode("latin-1"), "latin-1"


def read_interfile_header(path: str | os.PathLike[str]) -> InterfileHeader:
    """Parse an Interfile header, UTF-8 (or Latin-1 with a warning: :func:`decode_header`)."""
    p = Path(path)
    try:
        if p.is_dir():
            raise FileFormatError(f"{p}: is a folder, not an Interfile header")
        size = p.stat().st_size
        if size > MAX_HEADER_BYTES:
            raise FileFormatError(
                f"{p}: {size} bytes, too large for an Interfile header (at most {MAX_HEADER_BYTES}); "
                "is it the data file?"
            )
        raw = p.read_bytes()
    except FileNotFoundError as exc:
        raise FileFormatError(f"{p}: no such file") from exc
    except OSError as exc:
        raise FileFormatError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    if b"\0" in raw:
        raise FileFormatError(f"{p}: holds NUL bytes; not an Interfile header (a binary file?)")
    text, encoding = decode_header(raw, path=p)
    return parse_interfile(text, path=p, encoding=encoding)


def is_interfile_path(path: str | os.PathLike[str]) -> bool:
    """A header suffix gcomreg reads as Interfile (``.h00``, ``.hs``, ``.hv``, ``.hct``, ...)."""
    return Path(path).suffix.lower() in (*PROJECTION_SUFFIXES, *VOLUME_SUFFIXES)


def is_interfile_projection_path(path: str | os.PathLike[str]) -> bool:
    return Path(path).suffix.lower() in PROJECTION_SUFFIXES


def _data_path(h: InterfileHeader) -> Path:
    name = h.get("name of data file")
    if name:
        name = name.strip().strip('"')
        # SIMIND on Windows may write a path; the data file sits beside the header.
        found = h.path.parent / Path(name.replace("\\", "/")).name
        if h.encoding == "latin-1" and not found.exists():
            # a Latin-1 header beside a data file whose name is in the same bytes (a Latin-1 file system)
            same_bytes = h.path.parent / os.fsdecode(found.name.encode("latin-1"))
            if same_bytes.exists():
                return same_bytes
        return found
    guess = _DATA_SUFFIX.get(h.path.suffix.lower())
    if guess is None:
        raise FileFormatError(f"{h.path}: 'name of data file' is missing")
    return h.path.with_suffix(guess)


def _dtype(h: InterfileHeader) -> np.dtype:
    fmt = re.sub(r"\s+", " ", (h.get("number format") or "float").strip().lower())
    nbytes = h.integer("number of bytes per pixel", 4)
    order = (h.get("imagedata byte order") or "LITTLEENDIAN").strip().upper()
    endian = ">" if order.startswith("BIG") else "<"
    if fmt in ("float", "short float", "long float", "ieee float"):
        kind = "f"
    elif fmt in ("unsigned integer", "unsignedinteger"):
        kind = "u"
    elif fmt in ("signed integer", "integer", "int"):
        kind = "i"
    else:
        raise FileFormatError(f"{h.path}: unsupported number format {fmt!r}")
    if fmt == "long float":
        nbytes = 8
    if nbytes not in (1, 2, 4, 8) or (kind == "f" and nbytes < 4):
        raise FileFormatError(f"{h.path}: unsupported {fmt!r} with {nbytes} bytes per pixel")
    return np.dtype(f"{endian}{kind}{nbytes}")


@dataclass(frozen=True)
class _DataLayout:
    """Where a header's values are: ``count`` values of ``dtype`` from byte ``offset`` of ``path``,
    checked to be there (:func:`_layout`) before anything is allocated."""

    path: Path
    dtype: np.dtype
    offset: int
    count: int


def _layout(h: InterfileHeader, count: int, *, claim: str) -> _DataLayout:
    """The data file's layout, refused (naming the file and key) when the header's claim — ``count``
    values, described by ``claim`` for the message — does not fit the file; nothing is read."""
    dp = _data_path(h)
    dt = _dtype(h)
    key = "data offset in bytes"
    offset = h.integer(key, 0)
    if offset < 0:
        raise FileFormatError(f"{h.where(key)} := {offset}: a data offset must be 0 or more bytes")
    if not dp.exists():
        raise FileFormatError(f"{h.path}: data file {dp.name} is missing")
    if dp.is_dir():
        raise FileFormatError(f"{h.path}: data file {dp.name} is a folder")
    need = offset + count * dt.itemsize
    size = dp.stat().st_size
    if size < need:
        raise FileFormatError(
            f"{dp}: {size} bytes, but the header {h.path.name} claims {claim} of {dt} from byte {offset} "
            f"({need} bytes): a truncated data file or a wrong header"
        )
    return _DataLayout(dp, dt, offset, count)


def _read_data(layout: _DataLayout) -> NDArray[np.float32]:
    try:
        arr = np.fromfile(layout.path, dtype=layout.dtype, count=layout.count, offset=layout.offset)
    except OSError as exc:
        raise FileFormatError(f"{layout.path}: cannot read ({exc.strerror or exc})") from exc
    if arr.size != layout.count:
        raise FileFormatError(f"{layout.path}: holds {arr.size} values, the header claims {layout.count}")
    with np.errstate(over="ignore"):
        out = arr.astype(np.float32)
    if not np.all(np.isfinite(out)):
        raise FileFormatError(f"{layout.path}: the data hold NaN or Inf (or values beyond float32)")
    return out


def _write_data(path: Path, arr: NDArray[np.float32]) -> None:
    with atomic_path(path) as tmp:
        np.ascontiguousarray(arr, dtype="<f4").tofile(tmp)


# --------------------------------------------------------------------------- projections
def _program_major(h: InterfileHeader) -> int | None:
    v = h.get("program version")
    m = re.search(r"(\d+)", v or "")
    return int(m.group(1)) if m else None


def _is_simind(h: InterfileHeader) -> bool:
    return "simind" in (h.get("originating system") or "").lower() or h.path.suffix.lower() == ".h00"


def _angles(h: InterfileHeader, n: int, *, simind: bool) -> tuple[float, ...]:
    extent = h.checked("extent of rotation", "arc_deg", 360.0 if simind else None)
    start = h.checked("start angle", "angle_deg", 0.0)
    direction = (h.get("direction of rotation") or ("CCW" if simind else "CW")).strip().upper()
    if direction not in ("CW", "CCW"):
        raise FileFormatError(f"{h.path}: direction of rotation {direction!r} (expected CW or CCW)")
    step = extent / n
    k = np.arange(n)
    if simind:  # PyTomography 3.4 simind.get_metadata
        theta = -start + k * step if direction == "CCW" else start - k * step
    else:  # STIR InterfilePDFSHeaderSPECT: CW = negative azimuthal sampling
        theta = start + k * step if direction == "CCW" else start - k * step
    return tuple(float(t) for t in np.mod(theta, 360.0))


def _radius_list(values: Sequence[float], where: str, *, scale: float = 1.0) -> tuple[float, ...]:
    try:
        if len(values) == 1:
            return (check_number(values[0] * scale, "radius_mm", where=where),)
        return check_numbers([v * scale for v in values], "radius_mm", where=where)
    except InputError as exc:
        raise FileFormatError(str(exc) + (" (read in cm, times 10)" if scale != 1.0 else "")) from exc


def _radii(h: InterfileHeader, n: int, *, simind: bool) -> tuple[float, ...]:
    orbit = re.sub(r"[\s_-]", "", (h.get("orbit") or "circular").lower())
    radii = h.floats("radii")
    key = "radii"
    if radii is None and orbit == "noncircular":
        lst = h.floats("radius")
        radii, key = (lst, "radius") if lst is not None and len(lst) > 1 else (None, key)
    if radii is not None:  # STIR's radii := {...} (also written by gcomreg into .h00), mm
        if len(radii) != n:
            raise FileFormatError(f"{h.path}: {len(radii)} radii for {n} projections")
        return _radius_list(radii, h.where(key))
    cor = h.get("non-uniform orbit file") if simind else None
    if simind and (cor or orbit == "noncircular"):
        cp = h.path.parent / Path((cor or h.path.with_suffix(".cor").name).strip()).name
        if not cp.is_file():
            raise FileFormatError(f"{h.path}: non-circular orbit, but the orbit file {cp.name} is missing")
        if cp.stat().st_size > MAX_HEADER_BYTES:
            raise FileFormatError(f"{cp}: {cp.stat().st_size} bytes, too large for an orbit file")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # numpy warns about empty files: refused below
                vals = np.loadtxt(cp, ndmin=2)[:, 0]
        except (ValueError, IndexError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{cp}: not a table of numbers ({exc})") from exc
        if vals.size != n:
            raise FileFormatError(f"{cp}: {vals.size} radii for {n} projections")
        return _radius_list(list(vals), f"{cp}: the radius", scale=10.0)  # cm → mm (PyTomography: cm)
    r = h.floats("radius")
    if not r:
        raise FileFormatError(f"{h.path}: no radius of rotation ('Radius', 'radii' or an orbit file)")
    if len(r) == n and n > 1:
        return _radius_list(r, h.where("radius"))
    major = _program_major(h)
    scale = 10.0 if simind and major is not None and major < 8 else 1.0  # SIMIND before V8: cm
    return _radius_list(r[:1], h.where("radius"), scale=scale)


def _window_levels(h: InterfileHeader) -> tuple[float, float] | None:
    """The energy window's (lower, upper) levels in keV, or None when the header has none."""
    levels = []
    for side in ("lower", "upper"):
        key = f"energy window {side} level"
        if not (h.get(key) or "").strip():
            key += " [1]"
        v = (h.get(key) or "").strip()
        if not v:
            return None
        levels.append(h.checked(key, "energy_kev"))
    return (min(levels), max(levels))


def simind_window_files(path: str | os.PathLike[str]) -> list[Path]:
    """The energy-window headers that belong together with ``path``: SIMIND's scattwin naming
    ``NAME_w1.h00, NAME_w2.h00, ...`` (``NAME_tot_w1.h00`` etc.), or for ``NAME.h00`` the files
    ``NAME_w2.h00, NAME_w3.h00, ...`` that gcomreg writes beside it (the same for ``.hs``).
    ``path`` comes first."""
    p = Path(path)
    m = re.match(r"^(.*_w)(\d+)$", p.stem)
    found = [p]
    if m:
        prefix = m.group(1)
        for q in sorted(p.parent.glob(f"{glob_escape(prefix)}*{p.suffix}")):
            mm = re.match(rf"^{re.escape(prefix)}(\d+)$", q.stem)
            if mm and q != p:
                found.append(q)
    else:
        for q in sorted(p.parent.glob(f"{glob_escape(p.stem)}_w*{p.suffix}")):
            if re.match(rf"^{re.escape(p.stem)}_w\d+$", q.stem):
                found.append(q)
    return found


def glob_escape(text: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", text)


def _assign_windows(headers: list[InterfileHeader]) -> list[tuple[str, InterfileHeader, EnergyWindow]]:
    """Name each file's window: photopeak (the window holding the photon energy, else the file
    given first), scatter_lower / scatter_upper (the nearest window below / above)."""
    named = []
    for h in headers:
        tag = (h.get("gcomreg window") or "").strip()
        lv = _window_levels(h)
        named.append((h, tag, lv))
    if all(tag for _, tag, _ in named):
        tags = [tag for _, tag, _ in named]
        if tags[0] != "photopeak" or len(set(tags)) != len(tags):
            raise FileFormatError(
                f"{headers[0].path}: 'gcomreg window' names {', '.join(tags)}: the first file must be the "
                "photopeak and each window named once"
            )
        out = []
        for h, tag, lv in named:
            lo, hi = lv if lv else (0.0, 0.0)
            out.append((tag, h, EnergyWindow(tag, (lo + hi) / 2.0, hi - lo)))
        return out
    energy = None
    for h in headers:
        e = h.get("photon energy")
        if e:
            try:
                energy = float(e.split()[0])
            except (ValueError, IndexError):
                continue
            energy = _checked(energy, "energy_kev", h.where("photon energy"))
            break
    peak = 0
    if energy is not None:
        for i, (_, _, lv) in enumerate(named):
            if lv and lv[0] <= energy <= lv[1]:
                peak = i
                break
    h0, _, lv0 = named[peak]
    lo0, hi0 = lv0 if lv0 else (126.45, 154.55)
    out = [("photopeak", h0, EnergyWindow("photopeak", (lo0 + hi0) / 2.0, hi0 - lo0))]
    below = [(lv[1], i) for i, (_, _, lv) in enumerate(named) if i != peak and lv and lv[1] <= lo0 + 1e-6]
    above = [(-lv[0], i) for i, (_, _, lv) in enumerate(named) if i != peak and lv and lv[0] >= hi0 - 1e-6]
    used = {peak}
    for role, cands in (("scatter_lower", below), ("scatter_upper", above)):
        if cands:
            _, i = max(cands)
            h, _, lv = named[i]
            assert lv is not None
            out.append((role, h, EnergyWindow(role, (lv[0] + lv[1]) / 2.0, lv[1] - lv[0])))
            used.add(i)
    ignored = [str(named[i][0].path.name) for i in range(len(named)) if i not in used]
    if ignored:
        warnings.warn(
            f"energy windows not used (only the photopeak and the nearest scatter window below "
            f"and above are): {', '.join(ignored)}",
            MethodWarning,
            stacklevel=3,
        )
    return out


def _collimator(h: InterfileHeader) -> Collimator:
    keys = ("gcomreg collimator fwhm at face (mm)", "gcomreg collimator fwhm slope")
    if h.get(keys[0]) and h.get(keys[1]):
        return Collimator(
            fwhm_at_face_mm=h.checked(keys[0], "fwhm_at_face_mm"),
            fwhm_slope=h.checked(keys[1], "fwhm_slope"),
            name=h.get("collimator") or "custom",
        )
    return Collimator()


@dataclass(frozen=True)
class _ProjectionHeader:
    """One window's header, its numbers checked and its data file's size checked, nothing read."""

    header: InterfileHeader
    n_u: int
    n_v: int
    n_views: int
    bin_mm: float
    layout: _DataLayout


def _projection_header(h: InterfileHeader) -> _ProjectionHeader:
    """Sizes and bin size of a projection header, each checked against its physical range, then
    the data file against the size they claim — before any per-view value is made."""
    n_u = int(h.checked("matrix size [1]", "n_bins"))
    n_v = int(h.checked("matrix size [2]", "n_bins"))
    key = "number of projections" if h.get("number of projections") else "total number of images"
    n = int(h.checked(key, "n_views"))
    bu = h.checked("scaling factor (mm/pixel) [1]", "bin_mm")
    bv = h.checked("scaling factor (mm/pixel) [2]", "bin_mm", bu)
    if abs(bu - bv) > 1e-3 * bu:
        raise FileFormatError(f"{h.path}: non-square detector pixels ({bu} x {bv} mm) are not supported")
    layout = _layout(h, n * n_u * n_v, claim=f"{n} projections of {n_v}x{n_u} bins")
    return _ProjectionHeader(h, n_u, n_v, n, bu, layout)


def _projection_geometry(ph: _ProjectionHeader, *, simind: bool) -> AcquisitionGeometry:
    h = ph.header
    try:
        return AcquisitionGeometry(
            angles_deg=_angles(h, ph.n_views, simind=simind),
            radius_mm=_radii(h, ph.n_views, simind=simind),
            n_u=ph.n_u,
            n_v=ph.n_v,
            bin_mm=ph.bin_mm,
            collimator=_collimator(h),
        )
    except InputError as exc:
        raise FileFormatError(f"{h.path}: {exc}") from exc


def _projection_counts(ph: _ProjectionHeader, *, simind: bool) -> NDArray[np.float32]:
    raw = _read_data(ph.layout).reshape(ph.n_views, ph.n_v, ph.n_u)  # (view, row, column)
    if simind:
        proj = np.transpose(raw[:, ::-1, ::-1], (0, 2, 1))  # proj[k, a, b] = raw[k, n_v-1-b, n_u-1-a]
    else:
        proj = np.transpose(raw, (0, 2, 1))  # STIR: (view, axial, tangential) → (view, u, v)
    return np.ascontiguousarray(proj, dtype=np.float32)


def read_interfile_projections(
    path: str | os.PathLike[str], *, windows: Sequence[str | os.PathLike[str]] | None = None
) -> ProjectionData:
    """SPECT projections from a SIMIND ``.h00`` or a STIR ``.hs`` header (with its data file).

    The energy windows of a SIMIND acquisition are separate files: by default the files of
    :func:`simind_window_files` are combined (photopeak plus the nearest scatter window below and
    above, by their energy levels), or ``windows`` lists the other windows' headers explicitly.
    Every number is checked against its physical range, and every window's data file against the
    size its header claims, before any data are read; negative counts are refused.
    """
    p = Path(path)
    h = read_interfile_header(p)
    simind = _is_simind(h) and p.suffix.lower() != ".hs"
    files = [p, *[Path(w) for w in windows]] if windows is not None else simind_window_files(p)
    headers = [h] + [read_interfile_header(f) for f in files[1:]]
    assigned = _assign_windows(headers) if len(headers) > 1 else [("photopeak", h, _assign_windows([h])[0][2])]
    parsed = {role: _projection_header(hh) for role, hh, _ in assigned}
    geoms = {role: _projection_geometry(ph, simind=simind) for role, ph in parsed.items()}
    g0 = geoms["photopeak"]
    for role, g in geoms.items():
        ph = parsed[role].header.path.name
        if (g.n_u, g.n_v, g.n_views, g.bin_mm) != (g0.n_u, g0.n_v, g0.n_views, g0.bin_mm):
            raise FileFormatError(
                f"{p}: the {role} window ({ph}: {g.n_views} views of {g.n_u}x{g.n_v} bins of {g.bin_mm:g} mm) "
                f"differs from the photopeak ({g0.n_views} views of {g0.n_u}x{g0.n_v} bins of {g0.bin_mm:g} mm)"
            )
        if not np.allclose(g.angles_deg, g0.angles_deg):
            raise FileFormatError(f"{p}: the {role} window ({ph}) has other view angles than the photopeak")
    arrays = {role: _projection_counts(ph, simind=simind) for role, ph in parsed.items()}
    for role, arr in arrays.items():
        if np.any(arr < 0):
            raise FileFormatError(f"{parsed[role].layout.path}: the {role} window holds negative counts")
        check_counts(arr, where=f"{parsed[role].layout.path} ({role})")  # warns when it holds no counts
    try:
        geometry = g0.with_windows(tuple(w for _, _, w in assigned))
    except InputError as exc:
        raise FileFormatError(f"{p}: {exc}") from exc
    meta: dict[str, object] = {}
    raw_meta = h.get("gcomreg metadata")
    if raw_meta:
        try:
            loaded = json.loads(raw_meta)
            meta.update(loaded if isinstance(loaded, dict) else {})
        except (json.JSONDecodeError, RecursionError):
            warnings.warn(f"{p}: 'gcomreg metadata' is not JSON; ignored", MethodWarning, stacklevel=2)
    meta.update(
        {
            "source": str(p),
            "format": "simind" if simind else "stir",
            "window_files": {role: str(hh.path.name) for role, hh, _ in assigned},
        }
    )
    return ProjectionData(geometry=geometry, windows=arrays, metadata=meta)


def _orbit_params(g: AcquisitionGeometry, path: Path) -> tuple[float, float, float, str]:
    """``(start, step, extent, direction)`` for equally spaced views of one rotation."""
    a = np.asarray(g.angles_deg)
    n = a.size
    if n == 1:
        return float(a[0]), 360.0, 360.0, "CCW"
    d = np.mod(np.diff(a) + 180.0, 360.0) - 180.0
    step = float(np.mean(d))
    if not np.allclose(d, step, atol=1e-4) or abs(step) < 1e-9:
        raise InputError(
            f"{path}: Interfile stores equally spaced views (one start angle and one step); these views are not"
        )
    direction = "CCW" if step > 0 else "CW"
    return float(a[0]), abs(step), abs(step) * n, direction


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def _projection_lines(
    data: ProjectionData, window: EnergyWindow, data_name: str, *, simind: bool, path: Path
) -> list[str]:
    g = data.geometry
    start, _step, extent, direction = _orbit_params(g, path)
    if simind:  # θ_k = −s + kΔ (CCW) or s − kΔ (CW), as PyTomography reads SIMIND
        s = (-start if direction == "CCW" else start) % 360.0
    else:
        s = start % 360.0
    r = np.asarray(g.radius_mm)
    circular = bool(np.allclose(r, r[0]))
    lo, hi = window.center_kev - window.width_kev / 2.0, window.center_kev + window.width_kev / 2.0
    lines = [
        "!INTERFILE :=",
        "!imaging modality := nucmed",
        "!originating system := " + ("simind" if simind else "gcomreg"),
        "!version of keys := 3.3",
        "program author := gcomreg",
        "program version := " + ("V8.0 (gcomreg, SIMIND-style)" if simind else "gcomreg"),
        "!GENERAL DATA :=",
        "!data offset in bytes := 0",
        f"!name of data file := {data_name}",
        "!GENERAL IMAGE DATA :=",
        "!type of data := Tomographic",
        "imagedata byte order := LITTLEENDIAN",
        "patient orientation := head_in",
        "patient rotation := supine",
        f";energy window lower level := {_fmt(lo)}" if simind else "number of energy windows := 1",
        f";energy window upper level := {_fmt(hi)}" if simind else f"energy window lower level[1] := {_fmt(lo)}",
    ]
    if not simind:
        lines.append(f"energy window upper level[1] := {_fmt(hi)}")
    lines += [
        f";# gcomreg window := {window.name}",
        "!number of energy windows := 1" if simind else ";",
        f"!total number of images := {g.n_views}",
        "!SPECT STUDY (General) :=",
        "number of detector heads := 1",
        f"!number of images/energy window := {g.n_views}",
        "!process status := acquired",
        "number of dimensions := 2",
        "matrix axis label [1] := bin coordinate",
        f"!matrix size [1] := {g.n_u}",
        f"!scaling factor (mm/pixel) [1] := {_fmt(g.bin_mm)}",
        "matrix axis label [2] := axial coordinate",
        f"!matrix size [2] := {g.n_v}",
        f"!scaling factor (mm/pixel) [2] := {_fmt(g.bin_mm)}",
        "!number format := short float" if simind else "!number format := float",
        "!number of bytes per pixel := 4",
        f"!number of projections := {g.n_views}",
        f"!extent of rotation := {_fmt(extent)}",
        "!SPECT STUDY (acquired data) :=",
        f"!direction of rotation := {direction}",
        f"start angle := {_fmt(s)}",
        "acquisition mode := stepped",
    ]
    if circular:
        lines += ["orbit := circular", f"Radius := {_fmt(float(r[0]))}"]
    else:
        lines += ["orbit := non-circular", "radii := {" + ", ".join(_fmt(float(v)) for v in r) + "}"]
        if simind:
            lines.append(f";# Non-Uniform Orbit File := {Path(data_name).with_suffix('.cor').name}")
    c = g.collimator
    lines += [
        f";# gcomreg collimator fwhm at face (mm) := {c.fwhm_at_face_mm:.9g}",
        f";# gcomreg collimator fwhm slope := {c.fwhm_slope:.9g}",
        f";# collimator := {c.name}",
    ]
    if simind:
        lines.append(f";# SIMIND: Photon Energy := {_fmt(data.geometry.windows[0].center_kev)}")
    if data.metadata:
        from gcomreg.io.motionfile import _jsonable

        lines.append(";# gcomreg metadata := " + json.dumps(_jsonable(data.metadata), separators=(",", ":")))
    lines.append("!END OF INTERFILE :=")
    return lines


def _window_header_paths(path: Path, n: int) -> list[Path]:
    return [path] + [path.with_name(f"{path.stem}_w{k}{path.suffix}") for k in range(2, n + 1)]


def _write_projections(path: str | os.PathLike[str], data: ProjectionData, *, simind: bool) -> Path:
    p = Path(path)
    want = ".h00" if simind else ".hs"
    if p.suffix.lower() != want:
        raise FileFormatError(f"{p}: {'SIMIND' if simind else 'STIR'} projections are written as NAME{want}")
    g = data.geometry
    heads = set(g.head)
    if len(heads) > 1:
        raise InputError(f"{p}: Interfile SPECT headers describe one head; this acquisition has {len(heads)}")
    headers = _window_header_paths(p, len(g.windows))
    # Every header's text first (it validates the orbit), so a refusal leaves nothing behind.
    texts = [
        "\n".join(_projection_lines(data, w, hp.with_suffix(".a00" if simind else ".s").name, simind=simind, path=p))
        + "\n"
        for hp, w in zip(headers, g.windows, strict=True)
    ]
    r = np.asarray(g.radius_mm)
    for hp, w, text in zip(headers, g.windows, texts, strict=True):
        proj = data.windows[w.name]  # (view, u, v)
        if simind:
            stored = np.transpose(proj, (0, 2, 1))[:, ::-1, ::-1]  # (view, row from +z, column)
        else:
            stored = np.transpose(proj, (0, 2, 1))  # (view, axial, tangential)
        _write_data(hp.with_suffix(".a00" if simind else ".s"), stored)
        if simind and not np.allclose(r, r[0]):
            atomic_write_text(hp.with_suffix(".cor"), "".join(f"{v / 10.0:.6f}\n" for v in r))
        atomic_write_text(hp, text)  # UTF-8
    return p


def write_simind_projections(path: str | os.PathLike[str], data: ProjectionData) -> Path:
    """Write SIMIND-style Interfile: ``NAME.h00`` + ``NAME.a00`` (float32) for the photopeak, and
    ``NAME_w2.h00``/``.a00``, ``NAME_w3...`` for the other windows; a non-circular orbit also
    goes to ``NAME.cor`` (cm, one line per view) and to ``radii := {...}`` (mm)."""
    return _write_projections(path, data, simind=True)


def write_stir_projections(path: str | os.PathLike[str], data: ProjectionData) -> Path:
    """Write STIR SPECT projection data: ``NAME.hs`` + ``NAME.s`` (float32, view × axial ×
    tangential); further windows as ``NAME_w2.hs``/``.s``. STIR reads ``start angle`` as an
    integer: a fractional start angle is refused."""
    start, _, _, _ = _orbit_params(data.geometry, Path(path))
    if abs(start - round(start)) > 1e-6:
        raise InputError(
            f"{path}: STIR reads the start angle as a whole number of degrees; this acquisition starts at {start:g}°"
        )
    return _write_projections(path, data, simind=False)


# --------------------------------------------------------------------------- volumes
def _spacings(h: InterfileHeader) -> list[float]:
    return [h.checked(f"scaling factor (mm/pixel) [{i}]", "voxel_mm", 1.0) for i in (1, 2, 3)]


def _affine_from_stir_keys(h: InterfileHeader, shape: tuple[int, int, int]) -> np.ndarray:
    sp = _spacings(h)
    if h.get("slice thickness (pixels)") and not h.get("scaling factor (mm/pixel) [3]"):
        key = "slice thickness (pixels)"
        sp[2] = _checked(sp[0] * h.number(key), "voxel_mm", h.where(key) + " (times the pixel size)")
    first = []
    for i in (1, 2, 3):
        key = f"first pixel offset (mm) [{i}]"
        v = h.get(key)
        first.append(h.checked(key, "position_mm") if v not in (None, "") else -sp[i - 1] * (shape[i - 1] - 1) / 2.0)
    lps = np.diag([*sp, 1.0])
    lps[:3, 3] = first
    return lps_ras(lps)  # STIR axes x, y, z taken as patient L, P, S (head-first supine)


def _volume(data: NDArray[np.float32], affine: NDArray[np.float64], path: Path) -> Volume:
    try:
        return Volume(np.ascontiguousarray(data), affine)
    except InputError as exc:
        raise FileFormatError(f"{path}: {exc}") from exc


def read_interfile_volume(path: str | os.PathLike[str]) -> Volume:
    """A 3-D image from an Interfile header (STIR ``.hv``, SIMIND ``.hct``).

    Array order x fastest (``matrix size [1]``), then y, then z. The affine: gcomreg's own
    comment key when present (files gcomreg wrote); for ``.hv`` STIR's keys with x, y, z =
    patient left, posterior, superior (LPS, head-first supine), the grid centred where ``first
    pixel offset`` is missing; for SIMIND's ``.hct`` PyTomography's layout (last axis reversed,
    LPS, centred), which matches the projections read from ``.h00``. Such volumes are returned
    with the x and y axes reversed (array along +R, +A; the same voxel centres), so that a
    centred grid is gcomreg's image grid. Sizes, voxel sizes and offsets are checked against their
    ranges, and the data file against the size they claim, before anything is read.
    """
    p = Path(path)
    h = read_interfile_header(p)
    key3 = next(
        (k for k in ("matrix size [3]", "number of slices", "total number of images") if h.get(k)), "matrix size [3]"
    )
    shape = (
        int(h.checked("matrix size [1]", "n_voxels")),
        int(h.checked("matrix size [2]", "n_voxels")),
        int(h.checked(key3, "n_voxels", 1)),
    )
    layout = _layout(h, math.prod(shape), claim="x".join(map(str, shape)) + " voxels")
    if h.floats("gcomreg affine (ras mm)") is None:  # the grid keys are checked before the data are read
        if p.suffix.lower() == ".hct":
            _spacings(h)
        else:
            _affine_from_stir_keys(h, shape)
    raw = _read_data(layout).reshape(shape[::-1])  # (z, y, x)
    data = np.ascontiguousarray(np.transpose(raw, (2, 1, 0)))
    own = h.floats("gcomreg affine (ras mm)")
    if own is not None:
        if len(own) != 16:
            raise FileFormatError(f"{path}: 'gcomreg affine (RAS mm)' needs 16 numbers")
        for axis in h.floats("gcomreg reversed axes") or []:
            if axis not in (1, 2, 3):
                raise FileFormatError(f"{path}: 'gcomreg reversed axes' lists axes 1, 2, 3 only")
            data = np.flip(data, axis=int(axis) - 1)
        return _volume(data, np.asarray(own).reshape(4, 4), p)
    if p.suffix.lower() == ".hct":
        # SIMIND density map, as PyTomography 3.4 reads it (simind.get_attenuation_map, "mu"
        # layout): the last axis reversed, object axes x, y, z = L, P, S, centred on the axis.
        data = data[:, :, ::-1]
        sp = _spacings(h)
        lps = np.diag([*sp, 1.0])
        lps[:3, 3] = -np.asarray(sp) * (np.asarray(shape) - 1) / 2.0
        affine = lps_ras(lps)
    else:
        affine = _affine_from_stir_keys(h, shape)
    # Reverse the L and P axes so the array runs along +R and +A: the same voxel centres, and on a
    # centred grid exactly gcomreg's image grid (geometry.image_affine), e.g. for a μ-map.
    data = np.ascontiguousarray(data[::-1, ::-1, :])
    flipped = affine.copy()
    flipped[:3, 3] = affine[:3, 3] + affine[:3, 0] * (shape[0] - 1) + affine[:3, 1] * (shape[1] - 1)
    flipped[:3, 0] = -affine[:3, 0]
    flipped[:3, 1] = -affine[:3, 1]
    return _volume(data, flipped, p)


def write_stir_volume(path: str | os.PathLike[str], volume: Volume) -> Path:
    """Write ``NAME.hv`` + ``NAME.v`` (float32, x fastest) with STIR's keys (axes L, P, S).

    An axis-aligned grid is stored with its axes reversed where they run against L, P or S
    (gcomreg's usual grids run along +R, +A), so STIR sees the right geometry. The exact affine
    and the reversed axes go into comment keys, which gcomreg reads back (round trip exact). An
    oblique or permuted grid is written as it is, with a warning: STIR would see it axis-aligned.
    """
    p = Path(path)
    if p.suffix.lower() != ".hv":
        raise FileFormatError(f"{p}: STIR images are written as NAME.hv (+ NAME.v)")
    sp = volume.spacing_mm
    lps_in = lps_ras(volume.affine)
    data = volume.data
    flips: list[int] = []
    if np.allclose(np.abs(lps_in[:3, :3]), np.diag(sp), atol=1e-6 * float(sp.max())):
        flips = [i for i in range(3) if lps_in[i, i] < 0]
        for i in flips:
            data = np.flip(data, axis=i)
    else:
        warnings.warn(
            f"{p}: the image grid is oblique or permuted; STIR's keys describe it as if it were "
            "axis-aligned (gcomreg reads the exact affine back)",
            MethodWarning,
            stacklevel=2,
        )
    stored = volume.affine.copy()
    for i in flips:
        stored[:3, 3] = stored[:3, 3] + stored[:3, i] * (volume.shape[i] - 1)
        stored[:3, i] = -stored[:3, i]
    lps = lps_ras(stored)
    nx, ny, nz = volume.shape
    lines = [
        "!INTERFILE :=",
        "!imaging modality := nucmed",
        "!version of keys := STIR4.0",
        "!GENERAL DATA :=",
        "!data offset in bytes := 0",
        f"!name of data file := {p.with_suffix('.v').name}",
        "!GENERAL IMAGE DATA :=",
        "!type of data := PET",
        "imagedata byte order := LITTLEENDIAN",
        "patient orientation := head_in",
        "patient rotation := supine",
        "!PET STUDY (General) :=",
        "!PET data type := Image",
        "process status := Reconstructed",
        "!number format := float",
        "!number of bytes per pixel := 4",
        "number of dimensions := 3",
        "matrix axis label [1] := x",
        f"!matrix size [1] := {nx}",
        f"scaling factor (mm/pixel) [1] := {sp[0]:.9g}",
        "matrix axis label [2] := y",
        f"!matrix size [2] := {ny}",
        f"scaling factor (mm/pixel) [2] := {sp[1]:.9g}",
        "matrix axis label [3] := z",
        f"!matrix size [3] := {nz}",
        f"scaling factor (mm/pixel) [3] := {sp[2]:.9g}",
        f"first pixel offset (mm) [1] := {lps[0, 3]:.9g}",
        f"first pixel offset (mm) [2] := {lps[1, 3]:.9g}",
        f"first pixel offset (mm) [3] := {lps[2, 3]:.9g}",
        "number of time frames := 1",
        ";# gcomreg affine (RAS mm) := {" + ", ".join(f"{v:.17g}" for v in volume.affine.ravel()) + "}",
        ";# gcomreg reversed axes := {" + ", ".join(str(i + 1) for i in flips) + "}",
        "!END OF INTERFILE :=",
    ]
    _write_data(p.with_suffix(".v"), np.transpose(data, (2, 1, 0)))
    atomic_write_text(p, "\n".join(lines) + "\n")
    return p


# --------------------------------------------------------------------------- dependencies
def companion_files(path: str | os.PathLike[str]) -> list[Path]:
    """The files a header depends on, for workflow dependency tracking: for an Interfile header
    its data file and, for SIMIND projections, the other energy-window headers with their data
    and the ``.cor`` orbit file it names; for gcomreg projections (``.nii``/``.nii.gz``) the
    ``.json`` sidecar. Files named but missing are listed too; any other path gives ``[]``."""
    p = Path(path)
    if str(p).lower().endswith((".nii", ".nii.gz")):
        from gcomreg.io.projections import sidecar_path

        side = sidecar_path(p)
        return [side] if side.exists() else []
    if not is_interfile_path(p):
        return []
    out: list[Path] = []
    heads = simind_window_files(p) if p.suffix.lower() in PROJECTION_SUFFIXES and p.exists() else [p]
    for i, hp in enumerate(heads):
        if i > 0:
            out.append(hp)
        try:
            h = read_interfile_header(hp)
        except FileFormatError:
            guess = _DATA_SUFFIX.get(hp.suffix.lower())
            if guess:
                out.append(hp.with_suffix(guess))
            continue
        out.append(_data_path(h))
        cor = h.get("non-uniform orbit file")
        if cor:
            out.append(hp.parent / Path(cor.strip()).name)
    return list(dict.fromkeys(out))
