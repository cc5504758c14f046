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
geometry (checked against gcomreg's projector with point sources, tests/test_io_interfile.py)
has view angle β = gcomreg's θ, object axes x = patient left, y = posterior, and projection bin
``r = −u``; so SIMIND view ``k`` is at ``θ_k = −start + kΔ`` (CCW) or ``start − kΔ`` (CW),
``Δ = extent / N`` (as PyTomography computes it), and gcomreg's ``proj[k, a, b]`` is the stored
``data[k, n_v − 1 − b, n_u − 1 − a]``. For STIR ``.hs`` the angle is STIR's
``start + kΔ`` (CCW) or ``start − kΔ`` (CW) taken as θ, tangential bins along u and axial
positions along +z (by the documents; STIR itself is not run here).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import AcquisitionGeometry, Collimator, EnergyWindow, ProjectionData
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
        if value != int(value):
            raise FileFormatError(f"{self.path}: {key!r} must be an integer, got {value}")
        return int(value)

    def floats(self, key: str) -> list[float] | None:
        """A list value: ``{a, b, c}`` or ``a,b,c`` or ``a b c``."""
        v = self.get(key)
        if v is None or not v.strip():
            return None
        try:
            return [float(t) for t in re.split(r"[,\s]+", v.strip().strip("{}").strip()) if t]
        except ValueError as exc:
            raise FileFormatError(f"{self.path}: {key!r} is not a list of numbers") from exc


def parse_interfile(text: str, *, path: Path) -> InterfileHeader:
    lines = text.splitlines()
    if not any(_norm_key(line.partition(":=")[0]) == "interfile" for line in lines[:20] if ":=" in line):
        raise FileFormatError(f"{path}: not an Interfile header (no '!INTERFILE :=' line)")
    plain: dict[str, str] = {}
    comment: dict[str, str] = {}
    for line in lines:
        if ":=" not in line:
            continue
        raw_key, _, value = line.partition(":=")
        key = _norm_key(raw_key)
        if not key:
            continue
        target = comment if raw_key.lstrip().startswith(";") else plain
        target.setdefault(key, value.strip())
    return InterfileHeader(path=path, keys={**comment, **plain})


def read_interfile_header(path: str | os.PathLike[str]) -> InterfileHeader:
    p = Path(path)
    try:
        text = p.read_text(encoding="latin-1")
    except FileNotFoundError as exc:
        raise FileFormatError(f"{p}: no such file") from exc
    except OSError as exc:
        raise FileFormatError(f"{p}: cannot read ({exc})") from exc
    return parse_interfile(text, path=p)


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
        return h.path.parent / Path(name.replace("\\", "/")).name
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
    try:
        return np.dtype(f"{endian}{kind}{nbytes}")
    except TypeError as exc:
        raise FileFormatError(f"{h.path}: unsupported {fmt!r} with {nbytes} bytes per pixel") from exc


def _read_data(h: InterfileHeader, count: int) -> NDArray[np.float32]:
    dp = _data_path(h)
    dt = _dtype(h)
    offset = h.integer("data offset in bytes", 0)
    if not dp.exists():
        raise FileFormatError(f"{h.path}: data file {dp.name} is missing")
    need = offset + count * dt.itemsize
    size = dp.stat().st_size
    if size < need:
        raise FileFormatError(f"{dp}: {size} bytes, the header needs {need} ({count} values of {dt})")
    arr = np.fromfile(dp, dtype=dt, count=count, offset=offset).astype(np.float32)
    if not np.all(np.isfinite(arr)):
        raise FileFormatError(f"{dp}: the data hold NaN or Inf")
    return arr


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
    extent = h.number("extent of rotation", 360.0 if simind else None)
    start = h.number("start angle", 0.0)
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


def _radii(h: InterfileHeader, n: int, *, simind: bool) -> tuple[float, ...]:
    orbit = re.sub(r"[\s_-]", "", (h.get("orbit") or "circular").lower())
    radii = h.floats("radii")
    if radii is None and orbit == "noncircular":
        lst = h.floats("radius")
        radii = lst if lst is not None and len(lst) > 1 else None
    if radii is not None:  # STIR's radii := {...} (also written by gcomreg into .h00), mm
        if len(radii) != n:
            raise FileFormatError(f"{h.path}: {len(radii)} radii for {n} projections")
        return tuple(radii)
    cor = h.get("non-uniform orbit file") if simind else None
    if simind and (cor or orbit == "noncircular"):
        cp = h.path.parent / Path((cor or h.path.with_suffix(".cor").name).strip()).name
        if not cp.exists():
            raise FileFormatError(f"{h.path}: non-circular orbit, but the orbit file {cp.name} is missing")
        try:
            vals = np.loadtxt(cp, ndmin=2)[:, 0]
        except ValueError as exc:
            raise FileFormatError(f"{cp}: not a table of numbers ({exc})") from exc
        if vals.size != n:
            raise FileFormatError(f"{cp}: {vals.size} radii for {n} projections")
        return tuple(float(v) * 10.0 for v in vals)  # cm → mm (PyTomography uses them as cm)
    r = h.floats("radius")
    if not r:
        raise FileFormatError(f"{h.path}: no radius of rotation ('Radius', 'radii' or an orbit file)")
    if len(r) == n and n > 1:
        return tuple(r)
    major = _program_major(h)
    scale = 10.0 if simind and major is not None and major < 8 else 1.0  # SIMIND before V8: cm
    return (r[0] * scale,)


def _window_levels(h: InterfileHeader) -> tuple[float, float] | None:
    lo = h.get("energy window lower level") or h.get("energy window lower level [1]")
    hi = h.get("energy window upper level") or h.get("energy window upper level [1]")
    try:
        if lo and hi and lo.strip() and hi.strip():
            a, b = float(lo.split()[0]), float(hi.split()[0])
            return (min(a, b), max(a, b))
    except ValueError:
        pass
    return None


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
                break
            except ValueError:
                pass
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
    a = h.get("gcomreg collimator fwhm at face (mm)")
    b = h.get("gcomreg collimator fwhm slope")
    if a and b:
        return Collimator(fwhm_at_face_mm=float(a), fwhm_slope=float(b), name=h.get("collimator") or "custom")
    return Collimator()


def _single_projection(h: InterfileHeader, *, simind: bool) -> tuple[AcquisitionGeometry, NDArray[np.float32]]:
    n_u = h.integer("matrix size [1]")
    n_v = h.integer("matrix size [2]")
    n = h.integer("number of projections", h.integer("total number of images", 0) or None)
    bu = h.number("scaling factor (mm/pixel) [1]")
    bv = h.number("scaling factor (mm/pixel) [2]", bu)
    if abs(bu - bv) > 1e-3 * bu:
        raise FileFormatError(f"{h.path}: non-square detector pixels ({bu} x {bv} mm) are not supported")
    if min(n_u, n_v, n) < 1 or bu <= 0:
        raise FileFormatError(f"{h.path}: bad matrix size, pixel size or number of projections")
    geom = AcquisitionGeometry(
        angles_deg=_angles(h, n, simind=simind),
        radius_mm=_radii(h, n, simind=simind),
        n_u=n_u,
        n_v=n_v,
        bin_mm=bu,
        collimator=_collimator(h),
    )
    raw = _read_data(h, n * n_u * n_v).reshape(n, n_v, n_u)  # (view, row, column)
    if simind:
        proj = np.transpose(raw[:, ::-1, ::-1], (0, 2, 1))  # proj[k, a, b] = raw[k, n_v-1-b, n_u-1-a]
    else:
        proj = np.transpose(raw, (0, 2, 1))  # STIR: (view, axial, tangential) → (view, u, v)
    return geom, np.ascontiguousarray(proj, dtype=np.float32)


def read_interfile_projections(
    path: str | os.PathLike[str], *, windows: Sequence[str | os.PathLike[str]] | None = None
) -> ProjectionData:
    """SPECT projections from a SIMIND ``.h00`` or a STIR ``.hs`` header (with its data file).

    The energy windows of a SIMIND acquisition are separate files: by default the files of
    :func:`simind_window_files` are combined (photopeak plus the nearest scatter window below and
    above, by their energy levels), or ``windows`` lists the other windows' headers explicitly.
    Negative counts are refused.
    """
    p = Path(path)
    h = read_interfile_header(p)
    simind = _is_simind(h) and p.suffix.lower() != ".hs"
    files = [p, *[Path(w) for w in windows]] if windows is not None else simind_window_files(p)
    headers = [h] + [read_interfile_header(f) for f in files[1:]]
    assigned = _assign_windows(headers) if len(headers) > 1 else [("photopeak", h, _assign_windows([h])[0][2])]
    geoms, arrays = {}, {}
    for role, hh, _ in assigned:
        g, arr = _single_projection(hh, simind=simind)
        geoms[role], arrays[role] = g, arr
    g0 = geoms["photopeak"]
    for role, g in geoms.items():
        if (g.n_u, g.n_v, g.n_views, g.bin_mm) != (g0.n_u, g0.n_v, g0.n_views, g0.bin_mm) or not np.allclose(
            g.angles_deg, g0.angles_deg
        ):
            raise FileFormatError(f"{p}: the {role} window's geometry differs from the photopeak's")
    for role, arr in arrays.items():
        if np.any(arr < 0):
            raise FileFormatError(f"{p}: the {role} window holds negative counts")
    geometry = g0.with_windows(tuple(w for _, _, w in assigned))
    meta: dict[str, object] = {}
    raw_meta = h.get("gcomreg metadata")
    if raw_meta:
        try:
            loaded = json.loads(raw_meta)
            meta.update(loaded if isinstance(loaded, dict) else {})
        except json.JSONDecodeError:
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
        atomic_write_text(hp, text)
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
def _affine_from_stir_keys(h: InterfileHeader, shape: tuple[int, int, int]) -> np.ndarray:
    sp = [h.number(f"scaling factor (mm/pixel) [{i}]", 1.0) for i in (1, 2, 3)]
    if h.get("slice thickness (pixels)") and not h.get("scaling factor (mm/pixel) [3]"):
        sp[2] = sp[0] * h.number("slice thickness (pixels)")
    first = []
    for i in (1, 2, 3):
        v = h.get(f"first pixel offset (mm) [{i}]")
        first.append(float(v) if v not in (None, "") else -sp[i - 1] * (shape[i - 1] - 1) / 2.0)
    lps = np.diag([*sp, 1.0])
    lps[:3, 3] = first
    return lps_ras(lps)  # STIR axes x, y, z taken as patient L, P, S (head-first supine)


def read_interfile_volume(path: str | os.PathLike[str]) -> Volume:
    """A 3-D image from an Interfile header (STIR ``.hv``, SIMIND ``.hct``).

    Array order x fastest (``matrix size [1]``), then y, then z. The affine: gcomreg's own
    comment key when present (files gcomreg wrote); for ``.hv`` STIR's keys with x, y, z =
    patient left, posterior, superior (LPS, head-first supine), the grid centred where ``first
    pixel offset`` is missing; for SIMIND's ``.hct`` PyTomography's layout (last axis reversed,
    LPS, centred), which matches the projections read from ``.h00``. Such volumes are returned
    with the x and y axes reversed (array along +R, +A; the same voxel centres), so that a
    centred grid is gcomreg's image grid.
    """
    h = read_interfile_header(path)
    shape = (
        h.integer("matrix size [1]"),
        h.integer("matrix size [2]"),
        h.integer("matrix size [3]", h.integer("number of slices", h.integer("total number of images", 1))),
    )
    if min(shape) < 1:
        raise FileFormatError(f"{path}: bad matrix size {shape}")
    raw = _read_data(h, int(np.prod(shape))).reshape(shape[::-1])  # (z, y, x)
    data = np.ascontiguousarray(np.transpose(raw, (2, 1, 0)))
    own = h.floats("gcomreg affine (ras mm)")
    if own is not None:
        if len(own) != 16:
            raise FileFormatError(f"{path}: 'gcomreg affine (RAS mm)' needs 16 numbers")
        for axis in h.floats("gcomreg reversed axes") or []:
            if int(axis) not in (1, 2, 3):
                raise FileFormatError(f"{path}: 'gcomreg reversed axes' lists axes 1, 2, 3 only")
            data = np.flip(data, axis=int(axis) - 1)
        return Volume(np.ascontiguousarray(data), np.asarray(own).reshape(4, 4))
    if Path(path).suffix.lower() == ".hct":
        # SIMIND density map, as PyTomography 3.4 reads it (simind.get_attenuation_map, "mu"
        # layout): the last axis reversed, object axes x, y, z = L, P, S, centred on the axis.
        data = data[:, :, ::-1]
        sp = [h.number(f"scaling factor (mm/pixel) [{i}]", 1.0) for i in (1, 2, 3)]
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
    return Volume(data, flipped)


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
