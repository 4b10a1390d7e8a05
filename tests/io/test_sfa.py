"""SFA film-profile readers/writers: long and wide CSV, series beside, HDF5."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from ehd_pipeline.data import FilmProfiles
from ehd_pipeline.errors import FormatError
from ehd_pipeline.io import sfa_csv, sfa_hdf5


def _profiles(series=True, h_err=True, coordinate="radial"):
    r = np.linspace(0, 40e-6, 9) if coordinate == "radial" else np.linspace(-20e-6, 20e-6, 9)
    t = np.array([0.0, 0.05, 0.1, 0.2])
    # a dimple-free parabolic gap closing in time: h = h0(t) + r^2 / 2R
    R = 0.02
    h = (200e-9 - 500e-9 * t)[:, None] + r[None, :] ** 2 / (2 * R)
    h[1, 3] = np.nan  # one missing fringe
    err = np.full_like(h, 0.5e-9) if h_err else None
    ser = {}
    if series:
        ts = np.linspace(0, 0.2, 11)
        ser = {
            "time": ts,
            "motor_position": 1e-6 * ts,
            "spring_deflection": 2e-9 * ts,
            "force": 150.0 * 2e-9 * ts,
            "central_separation": 200e-9 - 500e-9 * ts,
        }
    meta = {
        "spring_constant": 150.0,
        "radius_of_curvature": R,
        "fluid": "PDMS oil",
        "materials": "mica / PDMS",
        "layer_thickness": 5e-6,
        "viscosity": 0.97,
        "coordinate": coordinate,
        "temperature": 295.15,
    }
    return FilmProfiles(r=r, t=t, h=h, h_err=err, series=ser, metadata=meta)


def _same(a: FilmProfiles, b: FilmProfiles, rtol=1e-13):
    np.testing.assert_allclose(a.r, b.r, rtol=rtol)
    np.testing.assert_allclose(a.t, b.t, rtol=rtol)
    np.testing.assert_allclose(a.h, b.h, rtol=rtol)  # NaN positions must agree too
    if b.h_err is None:
        assert a.h_err is None
    else:
        np.testing.assert_allclose(a.h_err, b.h_err, rtol=rtol)
    assert set(a.series) == set(b.series)
    for k in b.series:
        np.testing.assert_allclose(a.series[k], b.series[k], rtol=rtol)
    for k in (
        "spring_constant",
        "radius_of_curvature",
        "layer_thickness",
        "viscosity",
        "temperature",
    ):
        assert a.metadata[k] == pytest.approx(b.metadata[k], rel=1e-15)
    for k in ("fluid", "materials", "coordinate"):
        assert a.metadata[k] == b.metadata[k]


# -- long CSV --------------------------------------------------------------------
LONG_EXAMPLE = """\
# radius_of_curvature: 2 cm
# viscosity: 0.97 mPa s
# temperature: 22 °C
# fluid: tetradecane
# operator: B. Someone
# coordinate: radial
t [ms], r [um], h [nm], h_err [nm]
0, 0.0, 201.3, 0.4
0, 2.5, 203.0, 0.4
50, 2.5, 188.0,
50, 0.0, 187.2, 0.5
100, 0.0, nan, 0.5
"""


def test_long_example(tmp_path):
    p = tmp_path / "run1.csv"
    p.write_text(LONG_EXAMPLE, encoding="utf-8")
    assert sfa_csv.detect_sfa_csv(p)
    (fp,) = sfa_csv.load_sfa_csv(p)
    np.testing.assert_allclose(fp.t, [0, 0.05, 0.1])
    np.testing.assert_allclose(fp.r, [0, 2.5e-6])
    expected = np.array([[201.3, 203.0], [187.2, 188.0], [np.nan, np.nan]]) * 1e-9
    np.testing.assert_allclose(fp.h, expected)  # (0.1 s, 2.5 um) has no row: NaN
    assert np.isnan(fp.h_err[1, 1]) and fp.h_err[1, 0] == pytest.approx(0.5e-9)
    m = fp.metadata
    assert m["radius_of_curvature"] == pytest.approx(0.02)
    assert m["viscosity"] == pytest.approx(0.97e-3)
    assert m["temperature"] == pytest.approx(295.15)
    assert m["fluid"] == "tetradecane" and m["coordinate"] == "radial"
    assert m["extra"]["operator"] == "B. Someone"
    assert fp.series == {}


@pytest.mark.parametrize(
    "kw", [dict(), dict(series=False), dict(h_err=False), dict(coordinate="lateral")]
)
def test_long_round_trip(tmp_path, kw):
    fp = _profiles(**kw)
    written = sfa_csv.write_sfa_csv(fp, tmp_path / "rt.csv")
    assert written[0].name == "rt.csv"
    assert (len(written) == 2) == bool(fp.series)
    if fp.series:
        assert written[1].name == "rt.series.csv"
    assert sfa_csv.detect_sfa_csv(written[0])
    (back,) = sfa_csv.load_sfa_csv(written[0])
    _same(back, fp)
    assert back.metadata["format"] == "sfa-csv-long"


def test_wide_round_trip_and_example(tmp_path):
    fp = _profiles(h_err=False)
    (p, _) = sfa_csv.write_sfa_csv(
        fp, tmp_path / "wide.csv", layout="wide", r_unit="mm", h_unit="um", time_unit="ms"
    )
    assert sfa_csv.detect_sfa_csv(p)
    (back,) = sfa_csv.load_sfa_csv(p)
    _same(back, fp, rtol=1e-12)
    assert back.metadata["format"] == "sfa-csv-wide"
    q = tmp_path / "w2.csv"
    q.write_text(
        "# h_unit: nm\nt [s] \\ r [um], 0.0, 2.5, 5.0\n0.0, 201.3, , 209.8\n0.05, 187.2, 188.0, nan\n"
    )
    (w,) = sfa_csv.load_sfa_csv(q)
    np.testing.assert_allclose(
        w.h, np.array([[201.3, np.nan, 209.8], [187.2, 188.0, np.nan]]) * 1e-9
    )
    with pytest.raises(ValueError, match="h_err"):
        sfa_csv.write_sfa_csv(_profiles(), tmp_path / "x.csv", layout="wide")


HEADER = "t [s], r [um], h [nm]\n"


@pytest.mark.parametrize(
    "body, match",
    [
        ("t [s], r [furlong], h [nm]\n0,0,1\n", r"column 'r'.*furlong.*allowed"),
        ("t [s], r [um], h [nm], colour [nm]\n0,0,1,2\n", r"not an SFA profile header"),
        (HEADER + "0,0\n", r"line 2: 2 values.*3 columns"),
        (HEADER + "0,0,1\n0,1,inf\n", r"line 3.*'h'.*infinite"),
        (HEADER + "0,0,1\nnan,1,2\n", r"line 3.*'t'.*non-finite"),
        (HEADER + "0,0,1\n0,,2\n", r"line 3.*'r'.*non-finite"),
        (HEADER + "1,0,1\n0,0,2\n", r"line 3.*time decreases"),
        (HEADER + "0,0,1\n0,0,2\n", r"line 3.*appears twice"),
        (HEADER + "0,0,1\n0,1,1\n1,0.5,1\n1,1.5,1\n2,0.25,1\n2,1.25,1\n", r"ragged grid"),
        (HEADER, r"no data rows"),
        (HEADER + "0,-1,1\n", r"negative positions.*lateral"),
        (HEADER + "0,0,abc\n", r"line 2.*'h'.*not a number"),
        (
            "# coordinate: polar\n" + HEADER + "0,0,1\n",
            r"'coordinate' must be 'radial' or 'lateral'",
        ),
        (
            "# radius_of_curvature: 2 furlong\n" + HEADER + "0,0,1\n",
            r"radius_of_curvature.*furlong",
        ),
        ("t [s] \\ r [um], 0, 1\n0, 1, 2\n", r"h_unit"),
        ("# h_unit: nm\nt [s] \\ r [um], 0, 1\n0, 1, 2\n0, 1, 2\n", r"line 4.*increase strictly"),
        ("# h_unit: nm\nt [s] \\ r [um], 1, 0\n0, 1, 2\n", r"strictly increasing"),
        ("# h_unit: nm\nt [s] \\ r [um], 0, 1\n0, 1, inf\n", r"line 3.*h\(r=1\).*infinite"),
        ("# h_unit: nm\nt [s] \\ r [um], 0, 1\n0, 1\n", r"line 3: 2 values"),
        ("# h_unit: parsec\nt [s] \\ r [um], 0, 1\n0, 1, 2\n", r"h_unit.*parsec.*allowed"),
        ("", r"no header line"),
    ],
)
def test_csv_bad_inputs(tmp_path, body, match):
    p = tmp_path / "bad.csv"
    p.write_text(body, encoding="utf-8")
    with pytest.raises(FormatError, match=match) as err:
        sfa_csv.load_sfa_csv(p)
    assert "bad.csv" in str(err.value)


def test_all_nan_rejected(tmp_path):
    p = tmp_path / "nan.csv"
    p.write_text(HEADER + "0,0,nan\n0,1,\n")
    with pytest.raises(FormatError, match="nan.csv.*no finite value"):
        sfa_csv.load_sfa_csv(p)


@pytest.mark.parametrize(
    "series, match",
    [
        ("time [s], motor_position [um]\n0, 1\n1, inf\n", r"line 3.*motor_position.*non-finite"),
        ("time [s], motor_position [um]\n1, 1\n0, 2\n", r"line 3.*time decreases"),
        ("motor_position [um]\n1\n", r"missing column 'time'"),
        ("time [s], colour [um]\n1, 2\n", r"unknown time series.*colour"),
        ("time [s], force [furlong]\n1, 2\n", r"force.*furlong.*allowed"),
    ],
)
def test_series_bad_inputs(tmp_path, series, match):
    p = tmp_path / "run.csv"
    p.write_text(HEADER + "0,0,1\n")
    (tmp_path / "run.series.csv").write_text(series)
    with pytest.raises(FormatError, match=match) as err:
        sfa_csv.load_sfa_csv(p)
    assert "run.series.csv" in str(err.value)


def test_truncated_csv(tmp_path):
    (p, *_) = sfa_csv.write_sfa_csv(_profiles(series=False), tmp_path / "full.csv")
    text = p.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(text[: len(text) - 9])
    with pytest.raises(FormatError, match=r"cut\.csv.*values, but the header names"):
        sfa_csv.load_sfa_csv(cut)


def test_detect_csv_is_specific(tmp_path):
    afm = tmp_path / "afm.csv"
    afm.write_text("time [s],height_piezo [nm],deflection [nm]\n0,1,2\n")
    series = tmp_path / "x.series.csv"
    series.write_text("time [s], motor_position [um]\n0, 1\n")
    other = tmp_path / "other.csv"
    other.write_text("t,r,h\n0,0,1\n")  # no units: not ours
    for p in (afm, series, other):
        assert not sfa_csv.detect_sfa_csv(p)
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\x89HDF\r\n\x1a\n\xff\xff")
    assert not sfa_csv.detect_sfa_csv(binary)


# -- HDF5 ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw", [dict(), dict(series=False, h_err=False), dict(coordinate="lateral")]
)
def test_hdf5_round_trip(tmp_path, kw):
    fp = _profiles(**kw)
    p = sfa_hdf5.write_sfa_hdf5(fp, tmp_path / "rt.h5")
    assert sfa_hdf5.detect_sfa_hdf5(p)
    (back,) = sfa_hdf5.load_sfa_hdf5(p)
    _same(back, fp)
    with h5py.File(p) as h5:
        assert h5.attrs["ehd_format"] == "sfa-profiles"
        assert h5["h"].attrs["unit"] == "nm" and h5["r"].attrs["unit"] == "um"
        np.testing.assert_allclose(h5["h"][0, 0], fp.h[0, 0] * 1e9, rtol=1e-13)


def test_hdf5_units_converted(tmp_path):
    p = tmp_path / "units.h5"
    with h5py.File(p, "w") as h5:
        h5.attrs["ehd_format"] = "sfa-profiles"
        h5.attrs["radius_of_curvature"] = 0.02
        h5.attrs["lab"] = "somewhere"
        for name, data, unit in (
            ("r", [0, 1, 2], "mm"),
            ("t", [0, 5], "ms"),
            ("h", [[1, 2, np.nan], [3, 4, 5]], "um"),
        ):
            h5.create_dataset(name, data=np.asarray(data, float)).attrs["unit"] = unit
        g = h5.create_group("series")
        g.create_dataset("time", data=[0.0, 1.0]).attrs["unit"] = "s"
        g.create_dataset("force", data=[0.0, 2.0]).attrs["unit"] = "mN"
    (fp,) = sfa_hdf5.load_sfa_hdf5(p)
    np.testing.assert_allclose(fp.r, [0, 1e-3, 2e-3])
    np.testing.assert_allclose(fp.t, [0, 5e-3])
    assert fp.h[1, 2] == pytest.approx(5e-6) and np.isnan(fp.h[0, 2])
    np.testing.assert_allclose(fp.series["force"], [0, 2e-3])
    assert fp.metadata["coordinate"] == "radial" and fp.metadata["extra"]["lab"] == "somewhere"


def _h5(path, **changes):
    fp = _profiles(series=True, h_err=True)
    sfa_hdf5.write_sfa_hdf5(fp, path)
    with h5py.File(path, "a") as h5:
        for key, value in changes.items():
            if key == "drop":
                del h5[value]
            elif key == "unit":
                h5[value[0]].attrs["unit"] = value[1]
            elif key == "data":
                name, data = value
                unit = h5[name].attrs["unit"]
                del h5[name]
                h5.create_dataset(name, data=data).attrs["unit"] = unit
            elif key == "attr":
                h5.attrs[value[0]] = value[1]
    return path


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(drop="h"), r"'/h' is missing"),
        (dict(unit=("r", "furlong")), r"'/r'.*furlong.*allowed"),
        (dict(data=("t", [0.0, 0.1, 0.05, 0.2])), r"'/t' is not strictly increasing"),
        (dict(data=("t", [0.0, np.nan, 0.1, 0.2])), r"'/t' has NaN or inf"),
        (dict(data=("h", np.full((4, 9), np.inf))), r"'/h' has infinite"),
        (dict(data=("h", np.ones((3, 9)))), r"'/h' has shape"),
        (dict(data=("series/force", np.array([np.inf] * 11))), r"'/series/force' has non-finite"),
        (dict(drop="series/time"), r"no 'time'"),
        (dict(attr=("coordinate", "polar")), r"'coordinate' must be 'radial' or 'lateral'"),
        (dict(attr=("spring_constant", "stiff")), r"'spring_constant' must be a number"),
    ],
)
def test_hdf5_bad_inputs(tmp_path, change, match):
    p = _h5(tmp_path / "bad.h5", **change)
    with pytest.raises(FormatError, match=match) as err:
        sfa_hdf5.load_sfa_hdf5(p)
    assert "bad.h5" in str(err.value)


def test_hdf5_truncated_and_foreign(tmp_path):
    p = sfa_hdf5.write_sfa_hdf5(_profiles(), tmp_path / "full.h5")
    data = p.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    assert not sfa_hdf5.detect_sfa_hdf5(cut)
    with pytest.raises(FormatError, match=r"cut\.h5"):
        sfa_hdf5.load_sfa_hdf5(cut)
    results = tmp_path / "results.h5"
    with h5py.File(results, "w") as h5:
        h5.attrs["ehd_pipeline_schema"] = "ehd-results/1"
    assert not sfa_hdf5.detect_sfa_hdf5(results)
    with pytest.raises(FormatError, match=r"results\.h5.*ehd_format"):
        sfa_hdf5.load_sfa_hdf5(results)
    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    assert not sfa_hdf5.detect_sfa_hdf5(text)
    with pytest.raises(FormatError, match=r"text\.h5.*HDF5"):
        sfa_hdf5.load_sfa_hdf5(text)


def test_real_afmformats_h5_not_claimed(shared_afm):
    assert not sfa_hdf5.detect_sfa_hdf5(shared_afm("fmt-hdf5-fd_version_0.13.3.h5"))


def test_csv_to_hdf5_and_back(tmp_path):
    fp = _profiles()
    (p, _) = sfa_csv.write_sfa_csv(fp, tmp_path / "a.csv")
    (from_csv,) = sfa_csv.load_sfa_csv(p)
    q = sfa_hdf5.write_sfa_hdf5(from_csv, tmp_path / "a.h5")
    (from_h5,) = sfa_hdf5.load_sfa_hdf5(q)
    _same(from_h5, fp)


def test_inputs_not_mutated(tmp_path):
    fp = _profiles()
    h = fp.h.copy()
    sfa_csv.write_sfa_csv(fp, tmp_path / "m.csv", h_unit="um")
    sfa_hdf5.write_sfa_hdf5(fp, tmp_path / "m.h5", h_unit="um")
    np.testing.assert_array_equal(fp.h, h)


def test_registry_dispatch(tmp_path):
    """Shared suffixes (.csv, .txt, .h5) reach our loaders by content."""
    import ehd_pipeline as ehd
    from ehd_pipeline.io import text
    from ehd_pipeline.io.registry import find_format

    fp = _profiles()
    (long_csv, _) = sfa_csv.write_sfa_csv(fp, tmp_path / "long.csv")
    (wide_txt,) = sfa_csv.write_sfa_csv(
        _profiles(series=False, h_err=False), tmp_path / "wide.txt", layout="wide"
    )
    h5 = sfa_hdf5.write_sfa_hdf5(fp, tmp_path / "p.h5")
    curve = _simple_curve()
    afm_txt = text.write_text(curve, tmp_path / "curve.txt")
    expected = {long_csv: "sfa-csv", wide_txt: "sfa-csv", h5: "sfa-hdf5", afm_txt: "ehd-text"}
    for path, name in expected.items():
        assert find_format(path).name == name, path
    (loaded,) = ehd.load(h5)
    _same(loaded, fp)
    # a numbered suffix nobody registers is sniffed by content
    numbered = tmp_path / "profiles.001"
    numbered.write_bytes(h5.read_bytes())
    assert find_format(numbered).name == "sfa-hdf5"


def _simple_curve():
    from ehd_pipeline.data import ForceCurve

    t = np.linspace(0, 1, 10)
    return ForceCurve(
        {
            "time": t,
            "height_piezo": 1e-6 * (1 - t),
            "deflection": 1e-9 * t,
            "segment": np.zeros(10, int),
        },
        {"spring_constant": 0.1},
    )


from hypothesis import given, settings, strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402


@settings(max_examples=20, deadline=None)
@given(n_t=st.integers(1, 6), n_r=st.integers(1, 6), data=st.data())
def test_long_csv_round_trip_with_holes(tmp_path_factory, n_t, n_r, data):
    """Random NaN holes survive the long CSV (written as nan, read back as NaN)."""
    h = data.draw(
        hnp.arrays(np.float64, (n_t, n_r), elements=st.floats(1e-9, 1e-6) | st.just(np.nan))
    )
    if np.all(np.isnan(h)):
        h[0, 0] = 1e-7
    fp = FilmProfiles(
        r=np.arange(n_r) * 1e-6, t=np.arange(n_t) * 0.1, h=h, metadata={"coordinate": "radial"}
    )
    (p,) = sfa_csv.write_sfa_csv(fp, tmp_path_factory.mktemp("sfa") / "h.csv")
    (back,) = sfa_csv.load_sfa_csv(p)
    np.testing.assert_allclose(back.h, fp.h, rtol=1e-14)


def test_hdf5_extra_metadata_and_datasets(tmp_path):
    p = FilmProfiles(
        r=[0.0, 1e-6],
        t=[0.0, 1.0],
        h=[[1e-8, 2e-8], [3e-8, np.nan]],
        metadata={"coordinate": "radial", "extra": {"note": "from FECO", "orders": [21, 20]}},
    )
    out = sfa_hdf5.write_sfa_hdf5(
        p, tmp_path / "p.h5", datasets={"feco/wavelength": (np.full((2, 2, 2), 5e-7), "m")}
    )
    back = sfa_hdf5.load_sfa_hdf5(out)[0]
    assert back.metadata["extra"] == {"note": "from FECO", "orders": "[21, 20]"}
    with h5py.File(out) as h5:
        assert h5["feco/wavelength"].attrs["unit"] == "m"
        assert h5["feco/wavelength"].shape == (2, 2, 2)
    with pytest.raises(FormatError, match="shadows a dataset"):
        sfa_hdf5.write_sfa_hdf5(p, tmp_path / "q.h5", datasets={"h": (np.zeros(2), "m")})
    with pytest.raises(FormatError, match="shadows a metadata key"):
        sfa_hdf5.write_sfa_hdf5(
            FilmProfiles(r=[0.0], t=[0.0], h=[[1e-8]], metadata={"extra": {"viscosity": "1"}}),
            tmp_path / "r.h5",
        )
    assert not (tmp_path / "q.h5").exists() and not (tmp_path / "r.h5").exists()
