"""Interfile: SIMIND .h00/.a00 and STIR .hs/.s projections, STIR .hv/.v and SIMIND .hct images.

Round trips for every format written; readers checked on headers written here by hand from the
formats' documents (SIMIND as PyTomography 3.4 reads it, STIR's InterfilePDFSHeaderSPECT and
image keys); PyTomography's own reader and projector on gcomreg's .h00 when the peers
environment (.venv-peers, `make peers`) is present.
"""

from __future__ import annotations

import json
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcomreg.cli.main import main
from gcomreg.errors import FileFormatError, InputError, MethodWarning
from gcomreg.geometry import AcquisitionGeometry, EnergyWindow, ProjectionData
from gcomreg.io.images import data_kind, read_projection_file, read_volume, write_image, write_projection_file
from gcomreg.io.interfile import companion_files, read_interfile_projections, read_interfile_volume
from gcomreg.volume import Volume

REPO = Path(__file__).resolve().parents[2]
#: Headers as other programs write them (STIR, SIMIND), with the data files made in each test.
DATA = REPO / "tests" / "data"
WINDOWS = (
    EnergyWindow("photopeak", 140.5, 28.1),
    EnergyWindow("scatter_lower", 120.0, 6.0),
    EnergyWindow("scatter_upper", 158.0, 6.0),
)


def acquisition(*, n_views=12, step=30.0, start=30.0, radii=None, windows=WINDOWS, seed=0):
    angles = tuple((start + step * np.arange(n_views)) % 360.0)
    r = radii if radii is not None else (200.0,)
    g = AcquisitionGeometry(angles_deg=angles, radius_mm=r, n_u=8, n_v=6, bin_mm=4.5, windows=windows)
    rng = np.random.default_rng(seed)
    return ProjectionData(
        g,
        {w.name: rng.poisson(5.0, (n_views, 8, 6)).astype(np.float32) for w in windows},
        metadata={"phantom": "test", "seed": seed, "counts": 1.5e6},
    )


def assert_same(a: ProjectionData, b: ProjectionData) -> None:
    ga, gb = a.geometry, b.geometry
    assert [w.name for w in ga.windows] == [w.name for w in gb.windows]
    for wa, wb in zip(ga.windows, gb.windows, strict=True):
        assert wa.center_kev == pytest.approx(wb.center_kev) and wa.width_kev == pytest.approx(wb.width_kev)
        assert np.array_equal(a.windows[wa.name], b.windows[wb.name])
    d = np.mod(np.asarray(ga.angles_deg) - np.asarray(gb.angles_deg) + 180.0, 360.0) - 180.0
    assert np.abs(d).max() < 1e-6
    np.testing.assert_allclose(ga.radius_mm, gb.radius_mm, rtol=1e-6)
    assert (ga.n_u, ga.n_v, ga.bin_mm) == (gb.n_u, gb.n_v, gb.bin_mm)
    assert ga.collimator.fwhm_at_face_mm == pytest.approx(gb.collimator.fwhm_at_face_mm)
    assert ga.collimator.fwhm_slope == pytest.approx(gb.collimator.fwhm_slope)


@pytest.mark.parametrize("suffix", [".h00", ".hs"])
@pytest.mark.parametrize(
    ("step", "radii"), [(30.0, None), (-30.0, tuple(180.0 + 5 * np.arange(12)))], ids=["ccw-circular", "cw-noncircular"]
)
def test_projection_round_trip(tmp_path, suffix, step, radii):
    data = acquisition(step=step, radii=radii)
    write_projection_file(tmp_path / f"acq{suffix}", data)
    back = read_projection_file(tmp_path / f"acq{suffix}")
    assert_same(data, back)
    assert {k: back.metadata[k] for k in data.metadata} == data.metadata  # provenance kept
    assert data_kind(tmp_path / f"acq{suffix}") == "projections"
    dat = ".a00" if suffix == ".h00" else ".s"
    deps = {p.name for p in companion_files(tmp_path / f"acq{suffix}")}
    assert {f"acq{dat}", f"acq_w2{suffix}", f"acq_w2{dat}", f"acq_w3{suffix}", f"acq_w3{dat}"} <= deps
    assert ("acq.cor" in deps) == (radii is not None and suffix == ".h00")


def test_projection_writers_refuse_what_interfile_cannot_hold(tmp_path):
    data = acquisition()
    g = data.geometry
    uneven = ProjectionData(
        AcquisitionGeometry(angles_deg=(0, 10, 30), radius_mm=(200,), n_u=8, n_v=6, bin_mm=4.5),
        {"photopeak": np.zeros((3, 8, 6), np.float32)},
    )
    with pytest.raises(InputError, match="equally spaced"):
        write_projection_file(tmp_path / "u.h00", uneven)
    with pytest.raises(InputError, match="whole number"):
        write_projection_file(tmp_path / "f.hs", acquisition(start=12.5))
    two_heads = ProjectionData(
        AcquisitionGeometry(
            angles_deg=g.angles_deg, radius_mm=(200,), head=(0,) * 6 + (1,) * 6, n_u=8, n_v=6, bin_mm=4.5
        ),
        {"photopeak": data.photopeak},
    )
    with pytest.raises(InputError, match="one head"):
        write_projection_file(tmp_path / "h.h00", two_heads)
    assert not list(tmp_path.iterdir())


def _simind_header(name, *, lower, upper, number_format="short float", nbytes=4, extra=()):
    return "\n".join(
        [
            "!INTERFILE :=",
            "!imaging modality := nucmed",
            "!originating system := simind",
            "!version of keys := 3.3",
            "program author := M Ljungberg, Lund University",
            "program version := V7.0.1",
            "!GENERAL DATA :=",
            "!data offset in bytes := 0",
            f"!name of data file := {name}.a00",
            "!GENERAL IMAGE DATA :=",
            "!type of data := tomographic",
            "imagedata byte order := LITTLEENDIAN",
            f";energy window lower level := {lower}",
            f";energy window upper level := {upper}",
            "!number of energy windows := 1",
            "!total number of images := 8",
            "!SPECT STUDY (General) :=",
            "!matrix size [1] := 6",
            "!matrix size [2] := 4",
            f"!number format := {number_format}",
            f"!number of bytes per pixel := {nbytes}",
            "scaling factor (mm/pixel) [1] := 4.4196",
            "scaling factor (mm/pixel) [2] := 4.4196",
            "!extent of rotation := 360",
            "!process status := acquired",
            "!number of projections := 8",
            "!SPECT STUDY (acquired data) :=",
            "!direction of rotation := CW",
            "start angle := 180.000",
            "orbit := circular",
            ";#Radius := 15.0",
            *extra,
            ";# SIMIND-SPECIFIC PARAMETERS :=",
            ";# SIMIND: Photon Energy := 140.500",
            "!END OF INTERFILE :=",
            "",
        ]
    )


def test_simind_header_with_energy_window_files(tmp_path):
    # SIMIND scattwin output: one file per window; w1 photopeak, w2 below, w3 above (V7: radius in cm).
    stored = {}
    for k, (lo, hi, fmt, nb, dt) in enumerate(
        [
            (126.45, 154.55, "short float", 4, "<f4"),
            (115.0, 126.45, "unsigned integer", 2, "<u2"),
            (154.55, 165.0, "short float", 4, "<f4"),
        ],
        start=1,
    ):
        name = f"scan_tot_w{k}"
        raw = np.zeros((8, 4, 6), dtype=dt)  # (view, row from the top = +z, column)
        for v in range(8):
            raw[v, v % 4, (v + k) % 6] = 10 * k + v
        raw.tofile(tmp_path / f"{name}.a00")
        stored[k] = raw
        (tmp_path / f"{name}.h00").write_text(_simind_header(name, lower=lo, upper=hi, number_format=fmt, nbytes=nb))
    data = read_interfile_projections(tmp_path / "scan_tot_w1.h00")
    g = data.geometry
    assert [w.name for w in g.windows] == ["photopeak", "scatter_lower", "scatter_upper"]
    assert g.window("scatter_lower").center_kev == pytest.approx((115.0 + 126.45) / 2)
    assert g.window("photopeak").width_kev == pytest.approx(154.55 - 126.45)
    # PyTomography: CW → θ_k = start − kΔ; V7 radius in cm; pixel size in mm.
    np.testing.assert_allclose(g.angles_deg, np.mod(180.0 - 45.0 * np.arange(8), 360.0))
    assert g.radius_mm == (150.0,) * 8 and g.bin_mm == pytest.approx(4.4196) and (g.n_u, g.n_v) == (6, 4)
    for k, role in ((1, "photopeak"), (2, "scatter_lower"), (3, "scatter_upper")):
        proj = data.windows[role]
        for v in range(8):
            a, b = 6 - 1 - (v + k) % 6, 4 - 1 - v % 4  # u = −column, v = −row
            assert proj[v, a, b] == 10 * k + v
            assert proj[v].sum() == 10 * k + v
    # Naming the scatter file first still finds the photopeak by the photon energy.
    again = read_interfile_projections(tmp_path / "scan_tot_w3.h00")
    assert np.array_equal(again.photopeak, data.photopeak)


def test_dew_reconstruction_reads_simind_windows_and_density_map(tmp_path, capsys):
    data = acquisition(n_views=12, windows=WINDOWS[:2])
    write_projection_file(tmp_path / "acq.h00", data)
    # A SIMIND density map on the acquisition's grid (8 × 8 × 6 voxels of 4.5 mm) is the μ-map grid.
    np.full((6, 8, 8), 0.15, "<f4").tofile(tmp_path / "mu.ict")
    (tmp_path / "mu.hct").write_text(
        "\n".join(
            [
                "!INTERFILE :=",
                "!name of data file := mu.ict",
                "!matrix size [1] := 8",
                "!matrix size [2] := 8",
                "!matrix size [3] := 6",
                *[f"scaling factor (mm/pixel) [{i}] := 4.5" for i in (1, 2, 3)],
                "!number format := short float",
                "!number of bytes per pixel := 4",
                "!END OF INTERFILE :=",
                "",
            ]
        )
    )
    code = main(
        [
            "reconstruct",
            str(tmp_path / "acq.h00"),
            "--mu",
            str(tmp_path / "mu.hct"),
            "--scatter-correction",
            "dew",
            "--iterations",
            "1",
            "--subsets",
            "2",
            "-o",
            str(tmp_path / "r.hv"),
            "-q",
        ]
    )
    assert code == 0, capsys.readouterr().err
    vol = read_volume(tmp_path / "r.hv")
    np.testing.assert_allclose(vol.affine, data.geometry.image_affine(), atol=1e-9)
    assert vol.shape == data.geometry.image_shape


def test_simind_noncircular_orbit_file_and_version_units(tmp_path):
    np.zeros((8, 4, 6), "<f4").tofile(tmp_path / "nc.a00")
    (tmp_path / "nc.cor").write_text("".join(f"{15 + 0.5 * k:.2f}\n" for k in range(8)))  # cm
    extra = ("orbit := noncircular", ";# Non-Uniform Orbit File := nc.cor")
    (tmp_path / "nc.h00").write_text(_simind_header("nc", lower=126, upper=154, extra=extra))
    g = read_interfile_projections(tmp_path / "nc.h00").geometry
    np.testing.assert_allclose(g.radius_mm, 150.0 + 5.0 * np.arange(8))
    assert tmp_path / "nc.cor" in companion_files(tmp_path / "nc.h00")
    # V8 and later: Radius in mm (a two-digit major version is not read as V1).
    text = (
        _simind_header("nc", lower=126, upper=154)
        .replace("V7.0.1", "V10.1")
        .replace(";#Radius := 15.0", "Radius := 150.0")
    )
    (tmp_path / "v10.h00").write_text(text)
    assert read_interfile_projections(tmp_path / "v10.h00").geometry.radius_mm[0] == 150.0


STIR_HS = """!INTERFILE  :=
!imaging modality := nucmed
name of data file := {name}.s
!version of keys := 3.3
!GENERAL DATA :=
!GENERAL IMAGE DATA :=
!type of data := Tomographic
imagedata byte order := {order}
number of energy windows:=1
energy window lower level[1]:=126
energy window upper level[1]:=154
!SPECT STUDY (General) :=
!number format := float
!number of bytes per pixel := 4
!number of projections := 6
!extent of rotation := 180
process status := acquired
!SPECT STUDY (acquired data):=
!direction of rotation := {direction}
start angle := 180
orbit := Non-circular
radii := {{150, 151, 153, 156, 160, 165}}
!matrix size [1] := 5
!scaling factor (mm/pixel) [1] := 3.32
!matrix size [2] := 4
!scaling factor (mm/pixel) [2] := 3.32
!END OF INTERFILE :=
"""


@pytest.mark.parametrize(("direction", "order", "sign"), [("CW", "LITTLEENDIAN", -1), ("CCW", "BIGENDIAN", 1)])
def test_stir_hs_with_noncircular_radii(tmp_path, direction, order, sign):
    raw = np.arange(6 * 4 * 5, dtype=np.float32).reshape(6, 4, 5)  # (view, axial, tangential)
    raw.astype(">f4" if order == "BIGENDIAN" else "<f4").tofile(tmp_path / "p.s")
    (tmp_path / "p.hs").write_text(STIR_HS.format(name="p", order=order, direction=direction))
    data = read_projection_file(tmp_path / "p.hs")
    g = data.geometry
    np.testing.assert_allclose(g.angles_deg, np.mod(180.0 + sign * 30.0 * np.arange(6), 360.0))
    assert g.radius_mm == (150.0, 151.0, 153.0, 156.0, 160.0, 165.0)
    assert (g.n_u, g.n_v, g.bin_mm) == (5, 4, pytest.approx(3.32))
    assert np.array_equal(data.photopeak, np.transpose(raw, (0, 2, 1)))
    assert g.window("photopeak").center_kev == pytest.approx(140.0)


def test_stir_hs_errors(tmp_path, capsys):
    (tmp_path / "p.hs").write_text(STIR_HS.format(name="p", order="LITTLEENDIAN", direction="CW"))
    with pytest.raises(FileFormatError, match="missing"):
        read_projection_file(tmp_path / "p.hs")
    np.zeros(10, "<f4").tofile(tmp_path / "p.s")
    with pytest.raises(FileFormatError, match="bytes"):
        read_projection_file(tmp_path / "p.hs")
    np.full(6 * 4 * 5, -1.0, "<f4").tofile(tmp_path / "p.s")
    with pytest.raises(FileFormatError, match="negative"):
        read_projection_file(tmp_path / "p.hs")
    np.zeros(6 * 4 * 5, "<f4").tofile(tmp_path / "p.s")
    (tmp_path / "bad.hs").write_text(
        STIR_HS.format(name="p", order="LITTLEENDIAN", direction="CW").replace(
            "radii := {150, 151, 153, 156, 160, 165}", "radii := {150, 151}"
        )
    )
    with pytest.raises(FileFormatError, match="2 radii for 6"):
        read_projection_file(tmp_path / "bad.hs")
    (tmp_path / "x.hs").write_text("not interfile\n")
    code = main(["reconstruct", str(tmp_path / "x.hs"), "-o", str(tmp_path / "r.nii.gz"), "-q"])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("Error:") and "not an Interfile header" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "r.nii.gz").exists()


def test_stir_hv_round_trip_and_hand_written(tmp_path):
    rng = np.random.default_rng(1)
    vol = Volume(
        rng.random((5, 6, 7)).astype(np.float32),
        np.array([[-2.0, 0, 0, 10.0], [0, -2.5, 0, -4.0], [0, 0, 3.0, 7.0], [0, 0, 0, 1]]),
    )
    write_image(tmp_path / "v.hv", vol)
    back = read_volume(tmp_path / "v.hv")
    assert np.array_equal(back.data, vol.data) and np.array_equal(back.affine, vol.affine)
    assert companion_files(tmp_path / "v.hv") == [tmp_path / "v.v"]
    # An oblique grid: exact for gcomreg, axis-aligned for STIR (with a warning).
    c, s = np.cos(0.2), np.sin(0.2)
    obl = Volume(vol.data, np.array([[2 * c, -2 * s, 0, 1], [2 * s, 2 * c, 0, 2], [0, 0, 3, 3], [0, 0, 0, 1]]))
    with pytest.warns(MethodWarning, match="oblique"):
        write_image(tmp_path / "o.hv", obl)
    assert np.array_equal(read_volume(tmp_path / "o.hv").affine, obl.affine)
    # gcomreg's usual grid (+R, +A, +S) is stored along L, P, S: STIR's keys alone give the same
    # voxel centres (the header without gcomreg's comment keys).
    grid = Volume(vol.data, np.array([[2.0, 0, 0, -4.0], [0, 2.5, 0, -6.25], [0, 0, 3.0, -9.0], [0, 0, 0, 1]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_image(tmp_path / "g.hv", grid)
    assert np.array_equal(read_volume(tmp_path / "g.hv").data, grid.data)
    text = (tmp_path / "g.hv").read_text()
    (tmp_path / "g_stir.hv").write_text("\n".join(ln for ln in text.splitlines() if "gcomreg" not in ln) + "\n")
    as_stir = read_volume(tmp_path / "g_stir.hv")
    np.testing.assert_allclose(as_stir.affine, grid.affine, atol=1e-6)
    assert np.array_equal(as_stir.data, grid.data)
    # A header as STIR writes it (no gcomreg key): x fastest, LPS axes, first pixel offset.
    raw = np.arange(4 * 5 * 6, dtype="<f4")
    raw.tofile(tmp_path / "s.v")
    (tmp_path / "s.hv").write_text((DATA / "stir_image.hv").read_text())
    s_vol = read_interfile_volume(tmp_path / "s.hv")
    assert s_vol.shape == (4, 5, 6)
    # STIR voxel (x=1, y=2, z=3) at LPS (−3 + 2, −4 + 4, 3·3.27), i.e. RAS (1, 0, 9.81); gcomreg
    # returns the array along +R, +A, so it is voxel (4−1−1, 5−1−2, 3).
    assert s_vol.data[2, 2, 3] == raw.reshape(6, 5, 4)[3, 2, 1]
    np.testing.assert_allclose(s_vol.affine @ [2, 2, 3, 1], [1.0, 0.0, 9.81, 1.0])
    np.testing.assert_allclose(s_vol.affine[:3, :3], np.diag([2.0, 2.0, 3.27]))


def test_simind_density_map_hct(tmp_path):
    raw = np.arange(4 * 5 * 6, dtype="<f4").reshape(6, 5, 4)  # (image, row, column) as stored
    raw.tofile(tmp_path / "d.ict")
    (tmp_path / "d.hct").write_text((DATA / "simind_density.hct").read_text())
    vol = read_volume(tmp_path / "d.hct")
    assert vol.shape == (4, 5, 6)
    # PyTomography's "mu" layout: object (L, P, S) = stored (column, row, reversed image); gcomreg's
    # array runs along +R, +A: voxel (i, j, k) is PyTomography's (3 − i, 4 − j, k).
    assert vol.data[2, 2, 0] == raw[5, 2, 1]
    np.testing.assert_allclose(
        vol.affine, np.array([[4.0, 0, 0, -6.0], [0, 4.0, 0, -8.0], [0, 0, 4.0, -10.0], [0, 0, 0, 1]])
    )


def test_convert_and_simulate_write_interfile(tmp_path, capsys, smooth_pair):
    ref, _ = smooth_pair
    write_image(tmp_path / "a.nii.gz", ref)
    assert main(["convert", str(tmp_path / "a.nii.gz"), str(tmp_path / "a.hv"), "-q"]) == 0
    assert main(["convert", str(tmp_path / "a.hv"), str(tmp_path / "b.nii.gz"), "-q"]) == 0
    back = read_volume(tmp_path / "b.nii.gz")
    assert np.array_equal(back.affine, read_volume(tmp_path / "a.nii.gz").affine)
    assert np.array_equal(back.data, ref.data)
    data = acquisition()
    write_projection_file(tmp_path / "p.nii.gz", data)
    assert main(["convert", str(tmp_path / "p.nii.gz"), str(tmp_path / "p.h00"), "-q"]) == 0, capsys.readouterr()
    assert_same(data, read_projection_file(tmp_path / "p.h00"))


def _peers_python() -> Path | None:
    for cand in (REPO / ".venv-peers" / "bin" / "python",):
        if cand.exists():
            ok = subprocess.run([str(cand), "-c", "import pytomography"], capture_output=True)
            if ok.returncode == 0:
                return cand
    return None


@pytest.mark.slow
def test_pytomography_reads_our_h00(tmp_path):
    """Independent reader: PyTomography's simind reader takes our .h00, and its own projector,
    given the same object in its axes (L, P, S), puts every view where ours did (CCW and CW
    orbits, start angles 0, 30 and 200 degrees)."""
    py = _peers_python()
    if py is None:
        pytest.skip("PyTomography peers environment (.venv-peers) not built; `make peers` builds it")
    from gcomreg.system.projector import SpectProjector

    n = 24
    cases = [(0.0, 30.0), (30.0, 30.0), (200.0, -6.0)]
    args, geoms = [], []
    for i, (start, step) in enumerate(cases):
        g = AcquisitionGeometry(
            angles_deg=tuple((start + step * np.arange(12)) % 360), radius_mm=(150.0,), n_u=n, n_v=n, bin_mm=4.0
        )
        x = np.zeros((n, n, n), np.float32)
        x[17, 8, 5], x[16, 8, 5], x[9, 15, 19] = 1.0, 0.5, 0.7
        d = tmp_path / f"c{i}"
        write_projection_file(
            d / "acq.h00", ProjectionData(g, {"photopeak": SpectProjector(g, resolution_model=False).forward(x)})
        )
        np.save(d / "object.npy", np.ascontiguousarray(x[::-1, ::-1, :]))
        args += [str(d / "acq.h00"), str(d / "object.npy")]
        geoms.append(g)
    out = subprocess.run(
        [str(py), str(REPO / "benchmarks" / "peers" / "pytomography_simind_check.py"), *args],
        capture_output=True,
        text=True,
        check=True,
    )
    results = [json.loads(line) for line in out.stdout.strip().splitlines() if line.startswith("{")]
    assert len(results) == len(cases)
    for res, g in zip(results, geoms, strict=True):
        assert res["shape"] == [12, n, n]
        assert res["radii_cm"] == [15.0] * 12 and res["dr_cm"] == pytest.approx([0.4] * 3)
        d_ang = np.mod(np.asarray(res["angles"]) - np.asarray(g.angles_deg) + 180, 360) - 180
        assert np.abs(d_ang).max() < 1e-3
        assert res["max_centroid_offset_bins"] < 0.05


def test_simulate_acquisition_writes_h00_and_hs(tmp_path, capsys, monkeypatch):
    from gcomreg.simulate import acquisition as core_simulate
    from tests.helpers.projector_double import sum_projector_factory

    monkeypatch.setattr(core_simulate, "spect_projector_factory", lambda geometry: sum_projector_factory(geometry))
    small = ["--size", "16", "--voxel-subsamples", "1", "--seed", "1"]
    assert main(["simulate", "acquisition", "mcat", "-o", str(tmp_path / "ref.nii.gz"), *small, "-q"]) == 0
    for name in ("acq.h00", "acq.hs"):
        code = main(["simulate", "acquisition", "mcat", "-o", str(tmp_path / name), *small, "-q"])
        assert code == 0, capsys.readouterr().err
        ref, got = read_projection_file(tmp_path / "ref.nii.gz"), read_projection_file(tmp_path / name)
        assert np.array_equal(got.photopeak, ref.photopeak)
        np.testing.assert_allclose(got.geometry.angles_deg, ref.geometry.angles_deg, atol=1e-6)
        assert (tmp_path / "acq_schedule.json").exists()


def test_estimate_reads_hv_images(tmp_path, capsys, smooth_pair):
    ref, mov = smooth_pair
    ref_p, mov_p = tmp_path / "ref.hv", tmp_path / "mov.hv"
    write_image(ref_p, ref)
    write_image(mov_p, mov)
    code = main(["estimate", str(ref_p), str(mov_p), "-o", str(tmp_path / "m.json"), "--method", "pa", "-q"])
    assert code == 0, capsys.readouterr().err


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    start=st.floats(0, 359.9),
    step=st.sampled_from([-30.0, -6.0, -3.0, 2.0, 3.0, 7.5, 45.0]),
    n=st.integers(2, 16),
    suffix=st.sampled_from([".h00", ".hs"]),
)
def test_orbit_round_trip_property(tmp_path_factory, start, step, n, suffix):
    if suffix == ".hs":
        start = float(round(start))  # STIR's start angle is a whole number
    g = AcquisitionGeometry(
        angles_deg=tuple((start + step * np.arange(n)) % 360), radius_mm=(210.0,), n_u=3, n_v=2, bin_mm=3.0
    )
    data = ProjectionData(g, {"photopeak": np.arange(n * 6, dtype=np.float32).reshape(n, 3, 2)})
    d = tmp_path_factory.mktemp("orbit")
    write_projection_file(d / f"p{suffix}", data)
    assert_same(data, read_projection_file(d / f"p{suffix}"))


def test_written_headers_have_the_keys_the_readers_need(tmp_path):
    """Line by line against the documents (runs without the peers environment): the keys STIR's
    InterfilePDFSHeaderSPECT.cxx parses, and the substrings PyTomography 3.4's simind reader
    searches for (its get_header_value takes the first line containing the key)."""
    data = acquisition(step=-30.0, start=30.0, windows=WINDOWS[:1])
    write_projection_file(tmp_path / "a.hs", data)
    write_projection_file(tmp_path / "a.h00", data)
    stir = (tmp_path / "a.hs").read_text().splitlines()
    need = {
        "name of data file": "a.s",
        "!number of projections": "12",
        "!extent of rotation": "360",
        "!direction of rotation": "CW",
        "start angle": "30",
        "orbit": "circular",
        "Radius": "200",
        "!matrix size [1]": "8",
        "!matrix size [2]": "6",
        "!scaling factor (mm/pixel) [1]": "4.5",
        "!scaling factor (mm/pixel) [2]": "4.5",
        "!number format": "float",
        "!number of bytes per pixel": "4",
        "imagedata byte order": "LITTLEENDIAN",
        "matrix axis label [1]": "bin coordinate",
        "matrix axis label [2]": "axial coordinate",
    }
    for key, value in need.items():
        lines = [ln for ln in stir if ln.split(":=")[0].strip().lstrip("!").lower() == key.lstrip("!").lower()]
        assert lines and lines[0].split(":=")[1].strip() == value, (key, lines)
    assert stir[0].startswith("!INTERFILE") and stir[-1].startswith("!END OF INTERFILE")
    simind = (tmp_path / "a.h00").read_text().splitlines()

    def first(sub: str) -> str:  # as PyTomography: the first line containing the key
        hit = [ln for ln in simind if sub in ln]
        assert hit, sub
        return hit[0].split(":=")[-1].replace(" ", "")

    assert first("program version ")[1:2] == "8"  # PyTomography: mm keys from V8 on
    assert first("matrix size [1]") == "8" and first("matrix size [2]") == "6"
    assert first("scaling factor (mm/pixel) [1]") == "4.5" and first("scaling factor (mm/pixel) [2]") == "4.5"
    assert first("extent of rotation") == "360" and first("number of projections") == "12"
    assert first("start angle") == "30" and first("direction of rotation") == "CW"
    assert first("Radius") == "200" and first("total number of images") == "12"
    assert first("number format") == "shortfloat" and first("number of bytes per pixel") == "4"
    assert first("name of data file") == "a.a00"
    assert first("energy window lower level") == "126.45" and first("energy window upper level") == "154.55"
