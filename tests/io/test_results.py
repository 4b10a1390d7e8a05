"""The HDF5 results schema: round trip, atomic writes, no silent overwrite, validation."""

import datetime as dt
import hashlib
import json

import h5py
import numpy as np
import pytest

import ehd_pipeline
from ehd_pipeline import EhdError, FilmProfiles, ForceCurve
from ehd_pipeline.errors import ResultsFileError
from ehd_pipeline.io import results
from ehd_pipeline.io.results import (
    SCHEMA,
    AnalysisRecord,
    NamedArray,
    Parameter,
    read_results,
    write_results,
)


def _curve(index=0, with_force=False):
    rng = np.random.default_rng(index)
    n = 200
    cols = {
        "time": np.cumsum(rng.uniform(1e-4, 2e-4, n)),
        "height_piezo": np.linspace(3e-6, 1e-6, n) + rng.normal(0, 1e-10, n),
        "height_measured": np.linspace(3e-6, 1e-6, n) + rng.normal(0, 1e-10, n),
        "segment": np.repeat([0, 1], n // 2),
    }
    meta = {
        "path": f"/data/spot{index}.jpk-force",
        "sha256": "ab" * 32,
        "format": "jpk-force",
        "index": index,
        "speed_approach": 1.1e-6,
        "instrument": "NanoWizard",
        "extra": {"vendor.key": "x", "n": 3},
    }
    if with_force:  # a file that stores force and no spring constant
        cols["force"] = rng.normal(0, 1e-10, n)
    else:
        cols["deflection"] = rng.normal(0, 1e-9, n)
        meta.update(spring_constant=0.0434937, sensitivity=2.739e-8)
    return ForceCurve(cols, meta)


def _profiles():
    r = np.linspace(0, 2e-5, 7)
    t = np.array([0.0, 0.5, 1.25])
    h = 1e-7 + np.outer(t, r) * 1e-3
    h[1, 3] = np.nan  # an unresolved fringe
    err = np.full_like(h, 2e-10)
    series = {
        "time": np.linspace(0, 1.25, 6),
        "motor_position": np.linspace(0, 1e-6, 6),
        "force": np.linspace(0, 5e-6, 6),
    }
    return FilmProfiles(
        r,
        t,
        h,
        err,
        series,
        {
            "radius_of_curvature": 0.014,
            "viscosity": 0.194,
            "fluid": "oil",
            "path": "/data/sfa.txt",
            "format": "sfa-text",
            "index": 0,
        },
    )


def _analysis(name="drainage-fit"):
    return AnalysisRecord(
        name=name,
        parameters={
            "radius": (5.0e-6, 1.2e-8, "m"),
            "slip_length": Parameter(2e-9, None, "m"),
            "offset": {"value": -1e-11, "stderr": 3e-13, "unit": "N"},
        },
        arrays={
            "model_force": (np.linspace(0, 1e-9, 50), "N"),
            "field": NamedArray(np.arange(12.0).reshape(3, 4), "Pa"),
            "mask": (np.array([True, False, True]), ""),
        },
        correlations=[[1.0, 0.3, -0.1], [0.3, 1.0, 0.0], [-0.1, 0.0, 1.0]],
        settings={"model": "drainage", "bounds": {"radius": [0, float("inf")]}},
        stages=["baseline", {"name": "contact", "method": "fit"}],
        statistics={"chisqr": 1.25, "nfev": 42},
        status="success",
        message="Fit succeeded.",
        measurements=[0, 1],
    )


def _write(path, **kw):
    return write_results(
        path,
        measurements=[_curve(0), _curve(1, with_force=True), _profiles()],
        analyses=[_analysis(), _analysis("second")],
        configuration={"fit": {"model": "drainage"}, "k": 0.05},
        **kw,
    )


def test_round_trip_is_exact(tmp_path):
    path = _write(tmp_path / "out.h5")
    res = read_results(path)
    originals = [_curve(0), _curve(1, with_force=True), _profiles()]
    assert len(res.measurements) == 3
    for orig, back in zip(originals[:2], res.measurements[:2]):
        assert isinstance(back, ForceCurve)
        assert set(back.columns) == set(orig.columns)
        for name, values in orig.columns.items():
            np.testing.assert_array_equal(back.columns[name], values)
            assert back.columns[name].dtype == values.dtype
        assert dict(back.metadata) == dict(orig.metadata)
    # provenance survives
    assert res.measurements[1].metadata["path"] == "/data/spot1.jpk-force"
    assert res.measurements[1].metadata["index"] == 1
    assert "spring_constant" not in res.measurements[1].metadata
    fp, fp0 = res.measurements[2], originals[2]
    for name in ("r", "t", "h", "h_err"):
        np.testing.assert_array_equal(getattr(fp, name), getattr(fp0, name))  # NaN equal
    assert np.isnan(fp.h[1, 3])
    assert dict(fp.series.items()).keys() == fp0.series.keys()
    for k in fp0.series:
        np.testing.assert_array_equal(fp.series[k], fp0.series[k])
    assert dict(fp.metadata) == dict(fp0.metadata)

    assert list(res.analyses) == ["drainage-fit", "second"]
    rec, orig = res.analyses["drainage-fit"], _analysis()
    assert list(rec.parameters) == ["radius", "slip_length", "offset"]
    assert rec.parameters["radius"] == Parameter(5.0e-6, 1.2e-8, "m")
    assert rec.parameters["slip_length"].stderr is None
    assert rec.parameters["offset"].unit == "N"
    for k, a in orig.arrays.items():
        np.testing.assert_array_equal(rec.arrays[k].values, a.values)
        assert rec.arrays[k].values.dtype == a.values.dtype
        assert rec.arrays[k].unit == a.unit
    np.testing.assert_array_equal(rec.correlations, orig.correlations)
    assert rec.correlated == ("radius", "slip_length", "offset")
    assert rec.settings["bounds"]["radius"][1] == float("inf")
    assert rec.stages == orig.stages and rec.stages_sha256 == orig.stages_sha256
    assert rec.statistics == {"chisqr": 1.25, "nfev": 42.0}
    assert rec.success and rec.message == "Fit succeeded."
    assert rec.measurements == (0, 1)

    assert res.schema == SCHEMA == "ehd-results/1"
    assert res.package_version == ehd_pipeline.__version__
    created = dt.datetime.fromisoformat(res.created)
    assert created.utcoffset() == dt.timedelta(0)
    assert abs((dt.datetime.now(dt.timezone.utc) - created).total_seconds()) < 3600
    assert res.configuration == {"fit": {"model": "drainage"}, "k": 0.05}
    assert (
        res.configuration_sha256
        == hashlib.sha256(res.attributes["configuration"].encode()).hexdigest()
    )


def test_file_layout_units_and_compression(tmp_path):
    """The documented layout, read with plain h5py (what another program sees)."""
    path = _write(tmp_path / "out.h5")
    with h5py.File(path, "r") as h5:
        assert h5.attrs["ehd_pipeline_schema"] == "ehd-results/1"
        assert json.loads(h5.attrs["configuration"]) == {"fit": {"model": "drainage"}, "k": 0.05}
        assert sorted(h5) == ["analysis", "raw"]
        g = h5["raw/0"]
        assert g.attrs["ehd_kind"] == "force_curve"
        assert g.attrs["spring_constant"] == 0.0434937
        assert g.attrs["sha256"] == "ab" * 32 and g.attrs["format"] == "jpk-force"
        assert json.loads(g.attrs["metadata_units"])["spring_constant"] == "N/m"
        assert json.loads(g.attrs["extra"]) == {"vendor.key": "x", "n": 3}
        units = {k: g[k].attrs["unit"] for k in g}
        assert units == {
            "time": "s",
            "height_piezo": "m",
            "height_measured": "m",
            "deflection": "m",
            "segment": "",
        }
        assert g["time"].compression == "gzip" and g["time"].fletcher32
        assert "force" in h5["raw/1"] and "deflection" not in h5["raw/1"]
        assert h5["raw/1/force"].attrs["unit"] == "N"
        assert h5["raw/2"].attrs["ehd_kind"] == "film_profiles"
        assert h5["raw/2/h"].shape == (3, 7) and h5["raw/2/series/force"].attrs["unit"] == "N"
        a = h5["analysis/drainage-fit"]
        assert a["parameters/radius"][()] == 5.0e-6
        assert a["parameters/radius"].attrs["unit"] == "m"
        assert a["parameters/radius"].attrs["stderr"] == 1.2e-8
        assert np.isnan(a["parameters/slip_length"].attrs["stderr"])
        assert a["arrays/field"].attrs["unit"] == "Pa"
        assert a.attrs["stages_sha256"] == hashlib.sha256(a.attrs["stages"].encode()).hexdigest()


def test_inputs_are_not_mutated_and_records_are_read_only():
    values = np.linspace(0, 1, 5)
    rec = AnalysisRecord("a", arrays={"x": (values, "m")})
    values[0] = 99.0
    assert rec.arrays["x"].values[0] == 0.0
    with pytest.raises(ValueError):
        rec.arrays["x"].values[1] = 1.0
    with pytest.raises(TypeError):
        rec.parameters["new"] = Parameter(1.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"name": "a/b"}, "without '/'"),
        ({"name": "a", "parameters": {"x": (1.0, 2.0)}}, "value, stderr, unit"),
        ({"name": "a", "arrays": {"s": (np.array(["a"]), "")}}, "numeric"),
        (
            {"name": "a", "parameters": {"x": (1, 0, "m")}, "correlations": [[1, 0], [0, 1]]},
            "shape",
        ),
        ({"name": "a", "settings": {"f": object()}}, "JSON"),
    ],
)
def test_bad_analysis_records(kwargs, match):
    with pytest.raises((TypeError, ValueError), match=match):
        AnalysisRecord(**kwargs)


def test_refuses_to_overwrite_without_the_flag(tmp_path):
    path = _write(tmp_path / "out.h5")
    before = path.read_bytes()
    with pytest.raises(ResultsFileError) as info:
        write_results(path, measurements=[_curve(5)])
    msg = str(info.value)
    assert str(path) in msg and "overwrite=True" in msg and "--force" in msg
    assert isinstance(info.value, EhdError)
    assert path.read_bytes() == before
    write_results(path, measurements=[_curve(5)], overwrite=True)
    assert len(read_results(path).measurements) == 1


def test_failure_mid_write_leaves_old_file_intact_and_no_temporary(tmp_path, monkeypatch):
    path = _write(tmp_path / "out.h5")
    before = path.read_bytes()
    seen = {}

    def explode(h5, analyses):
        seen["raw"] = list(h5["raw"])  # the raw group had been written
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(results, "_write_analyses", explode)
    with pytest.raises(RuntimeError, match="simulated"):
        write_results(
            path, measurements=[_curve(7), _curve(8)], analyses=[_analysis()], overwrite=True
        )
    assert sorted(seen["raw"]) == ["0", "1"]
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]
    # a new file: nothing at all is left behind
    with pytest.raises(RuntimeError):
        write_results(tmp_path / "new.h5", measurements=[_curve(7)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]
    assert len(read_results(path).measurements) == 3


def test_interrupt_mid_write_also_cleans_up(tmp_path, monkeypatch):
    def interrupt(h5, measurements, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(results, "_write_raw", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_results(tmp_path / "x.h5", measurements=[_curve()])
    assert list(tmp_path.iterdir()) == []


def test_measurements_from_an_iterator_are_written_one_at_a_time(tmp_path):
    """A generator (a map read as a stream) is consumed while the file is written; a bad
    item or an analysis index beyond the count found at the end leaves no file."""
    made = []

    def gen(n, bad_at=None):
        for i in range(n):
            made.append(i)
            yield np.zeros(3) if i == bad_at else _curve(i)

    out = write_results(tmp_path / "a.h5", measurements=gen(3), analyses=[_analysis("x")])
    assert len(read_results(out).measurements) == 3 and made == [0, 1, 2]
    with pytest.raises(ResultsFileError, match="measurement 1 is a ndarray"):
        write_results(tmp_path / "b.h5", measurements=gen(3, bad_at=1))
    rec = AnalysisRecord("y", measurements=(5,))
    with pytest.raises(ResultsFileError, match="refers to measurement"):
        write_results(tmp_path / "c.h5", measurements=gen(2), analyses=[rec])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h5"]


def test_write_rejects_bad_content(tmp_path):
    with pytest.raises(ResultsFileError, match="unique"):
        write_results(
            tmp_path / "a.h5",
            analyses=[_analysis("x"), _analysis("x")],
            measurements=[_curve(0), _curve(1)],
        )
    with pytest.raises(ResultsFileError, match="refers to measurement"):
        write_results(tmp_path / "a.h5", analyses=[_analysis("x")], measurements=[_curve(0)])
    with pytest.raises(ResultsFileError, match="expected ForceCurve"):
        write_results(tmp_path / "a.h5", measurements=[np.zeros(3)])
    with pytest.raises(ResultsFileError, match="configuration is not JSON"):
        write_results(tmp_path / "a.h5", configuration={"x": object()})
    assert list(tmp_path.iterdir()) == []


def _edit(name):
    """Corruptions of a valid file and the item the error must name."""

    def set_attr(obj, key, value):
        def f(h5):
            h5[obj].attrs[key] = value

        return f

    def delete(obj, key=None):
        def f(h5):
            if key is None:
                del h5[obj]
            else:
                del h5[obj].attrs[key]

        return f

    table = {
        "no schema": (delete("/", "ehd_pipeline_schema"), "ehd_pipeline_schema"),
        "other schema": (set_attr("/", "ehd_pipeline_schema", "nanite/1"), "nanite/1"),
        "newer version": (set_attr("/", "ehd_pipeline_schema", "ehd-results/2"), "upgrade"),
        "no created": (delete("/", "created"), "created"),
        "edited config": (set_attr("/", "configuration", '{"k":1}'), "configuration_sha256"),
        "bad config json": (set_attr("/", "configuration", "{"), "configuration"),
        "no raw": (delete("raw"), "/raw"),
        "no analysis": (delete("analysis"), "/analysis"),
        "gap in raw": (lambda h5: h5.move("raw/1", "raw/5"), "/raw must hold"),
        "wrong unit": (set_attr("raw/0/time", "unit", "ms"), "/raw/0/time"),
        "no unit": (delete("raw/0/height_piezo", "unit"), "'unit'"),
        "no kind": (delete("raw/0", "ehd_kind"), "ehd_kind"),
        "bad kind": (set_attr("raw/0", "ehd_kind", "image"), "ehd_kind"),
        # a curve needs a height: piezo or measured (files may record only the latter)
        "no height": (
            lambda h5: [
                h5["raw/0"].pop(n) for n in ("height_piezo", "height_measured") if n in h5["raw/0"]
            ],
            "height_piezo",
        ),
        "unknown column": (lambda h5: h5["raw/0"].create_dataset("volts", data=[1.0]), "volts"),
        "unknown metadata": (set_attr("raw/0", "colour", "red"), "colour"),
        "metadata unit": (
            set_attr("raw/0", "metadata_units", '{"spring_constant":"mN/m"}'),
            "spring_constant",
        ),
        "no h": (delete("raw/2/h"), "'h'"),
        "no stderr": (delete("analysis/second/parameters/radius", "stderr"), "stderr"),
        "stages edited": (set_attr("analysis/second", "stages", '["other"]'), "stages_sha256"),
        "no status": (delete("analysis/second", "status"), "status"),
        "bad index": (set_attr("analysis/second", "measurements", np.array([0, 9])), "9"),
        "no arrays": (delete("analysis/second/arrays"), "arrays"),
    }
    return table[name]


@pytest.mark.parametrize(
    "case",
    [
        "no schema",
        "other schema",
        "newer version",
        "no created",
        "edited config",
        "bad config json",
        "no raw",
        "no analysis",
        "gap in raw",
        "wrong unit",
        "no unit",
        "no kind",
        "bad kind",
        "no height",
        "unknown column",
        "unknown metadata",
        "metadata unit",
        "no h",
        "no stderr",
        "stages edited",
        "no status",
        "bad index",
        "no arrays",
    ],
)
def test_schema_validation_names_file_and_item(tmp_path, case):
    path = _write(tmp_path / "out.h5")
    edit, item = _edit(case)
    with h5py.File(path, "a") as h5:
        edit(h5)
    with pytest.raises(ResultsFileError) as info:
        read_results(path)
    msg = str(info.value)
    assert str(path) in msg and item in msg, msg


def test_not_a_results_file(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ResultsFileError, match="not an HDF5 file"):
        read_results(text)
    with pytest.raises(ResultsFileError, match="not found"):
        read_results(tmp_path / "missing.h5")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5.attrs["software"] = "afmformats"
    with pytest.raises(ResultsFileError, match="not an ehd_pipeline results file"):
        read_results(other)
    assert not results.is_results_file(other) and not results.is_results_file(text)
    assert results.is_results_file(_write(tmp_path / "ok.h5"))


def test_empty_results_file_round_trips(tmp_path):
    res = read_results(write_results(tmp_path / "e.h5"))
    assert res.measurements == () and dict(res.analyses) == {} and res.configuration == {}


def test_afmformats_cannot_read_results_files_as_documented(tmp_path):
    """The module docstring says afmformats' reader cannot read our layout; keep that true."""
    afmformats = pytest.importorskip("afmformats")
    from afmformats.formats.fmt_hdf5 import load_hdf5

    path = _write(tmp_path / "out.h5")
    with pytest.raises(afmformats.errors.FileFormatNotSupportedError):
        afmformats.load_data(path)
    with h5py.File(path, "r") as h5, pytest.raises((KeyError, ValueError)):
        for dd in load_hdf5(h5["raw"]):  # the /raw group alone: our column and key names
            afmformats.AFMForceDistance(dd["data"], dd["metadata"])


def test_real_jpk_curve_round_trip_matches_afmformats(shared_afm, tmp_path):
    """ehd.load -> results file -> read_results gives afmformats' arrays of the source file."""
    import afmformats

    src = shared_afm("fmt-jpk-fd_spot3-0192.jpk-force")
    curves = ehd_pipeline.load(src)
    path = write_results(tmp_path / "jpk.h5", measurements=curves)
    (back,) = read_results(path).measurements
    for name, values in curves[0].columns.items():
        np.testing.assert_array_equal(back.columns[name], values)
    (ref,) = afmformats.load_data(src)
    np.testing.assert_array_equal(back.height_piezo, ref["height (piezo)"])
    np.testing.assert_array_equal(back.time, ref["time"])
    np.testing.assert_array_equal(back.segment, ref["segment"])
    np.testing.assert_allclose(back.force, ref["force"], rtol=1e-12, atol=0)
    assert back.metadata["spring_constant"] == pytest.approx(ref.metadata["spring constant"])
    assert back.metadata["sha256"] == ehd_pipeline.data.file_sha256(src)


def test_extra_metadata_that_json_cannot_hold_is_kept_as_text(tmp_path):
    class Odd:
        def __str__(self):
            return "odd-value"

    extra = {"nested": {1: np.int64(5), "arr": np.arange(3)}, ("t", 1): Odd(), "big": "x" * 200_000}
    curve = _curve().with_metadata(extra=extra)
    back = read_results(write_results(tmp_path / "x.h5", measurements=[curve])).measurements[0]
    assert back.metadata["extra"]["nested"] == {"1": 5, "arr": [0, 1, 2]}
    assert back.metadata["extra"]["('t', 1)"] == "odd-value"
    assert len(back.metadata["extra"]["big"]) == 200_000


def test_parameter_roles_bounds_and_start_round_trip(tmp_path):
    rec = AnalysisRecord(
        "fit-x",
        parameters={
            "E": Parameter(1.0e6, 2e4, "Pa", vary=True, min=1e3, max=np.inf, init=3e6),
            "eta": Parameter(0.01, None, "Pa s", vary=False, init=0.01),
            "contact": Parameter(2.5e-6, 1e-9, "m"),
        },
    )
    path = write_results(tmp_path / "p.h5", analyses=[rec])
    back = read_results(path).analyses["fit-x"].parameters
    assert back["E"] == rec.parameters["E"] and back["E"].role == "fitted"
    assert back["E"].max == np.inf and back["E"].init == 3e6
    assert back["eta"].role == "fixed" and back["eta"].vary is False
    assert np.isnan(back["eta"].min) and back["eta"].init == 0.01
    assert back["contact"].role == "derived" and back["contact"].vary is None
    with h5py.File(path) as h5:  # what an h5py user sees
        a = h5["analysis/fit-x/parameters/E"].attrs
        assert (a["unit"], a["role"], bool(a["vary"]), a["min"], a["init"]) == (
            "Pa",
            "fitted",
            True,
            1e3,
            3e6,
        )
        assert "vary" not in h5["analysis/fit-x/parameters/contact"].attrs
    with pytest.raises(ValueError, match="vary"):
        Parameter(1.0, None, "m", min=0.0)  # bounds without saying fitted or fixed


def test_residual_convention_is_stored_with_the_array(tmp_path):
    data, model = np.array([1.0, 2.0, 4.0]), np.array([1.5, 2.0, 3.0])
    arrays = results.residual_arrays(
        data, model, 0.5, "N", data_name="force", model_name="model_force", sigma_source="test"
    )
    np.testing.assert_array_equal(arrays["residual"].values, [-1.0, 0.0, 2.0])  # data - model
    rec = AnalysisRecord(
        "fit-r", arrays={"force": (data, "N"), "model_force": (model, "N"), **arrays}
    )
    path = write_results(tmp_path / "r.h5", analyses=[rec])
    back = read_results(path).analyses["fit-r"].arrays
    assert back["residual"].attributes["definition"] == "(data - model) / sigma"
    assert back["residual"].attributes["sign"] == "data - model"
    assert back["residual"].attributes["sigma"] == "sigma" and back["sigma"].unit == "N"
    np.testing.assert_array_equal(back["sigma"].values, [0.5, 0.5, 0.5])
    with h5py.File(path) as h5:
        assert h5["analysis/fit-r/arrays/residual"].attrs["model"] == "model_force"


def test_read_results_gives_dataframes_and_load_gives_the_measurements(tmp_path):
    pd = pytest.importorskip("pandas")
    rec = AnalysisRecord(
        "fit-x",
        parameters={"E": Parameter(1.0e6, 2e4, "Pa", vary=True, min=0, max=1e9, init=3e6)},
        arrays={
            "separation": (np.linspace(0, 1e-7, 5), "m"),
            "force": (np.ones(5), "N"),
            "field": (np.zeros((2, 2)), "Pa"),
        },
        settings={"model": "ehd", "fit_range": [1e-9, None]},
        statistics={"chisqr": 4.0},
        measurements=[0],
    )
    path = write_results(tmp_path / "t.h5", measurements=[_curve(0)], analyses=[rec])
    t = ehd_pipeline.read_results(path)
    assert isinstance(t.parameters, pd.DataFrame)
    row = t.parameters.iloc[0]
    assert (
        row["analysis"],
        row["parameter"],
        row["value"],
        row["unit"],
        row["role"],
        row["init"],
    ) == ("fit-x", "E", 1.0e6, "Pa", "fitted", 3e6)
    a = t.analyses.set_index("analysis").loc["fit-x"]
    assert a["fit_range_min [m]"] == 1e-9 and np.isnan(a["fit_range_max [m]"])
    assert a["chisqr"] == 4.0
    assert list(t.arrays["fit-x"].columns) == ["separation [m]", "force [N]"]
    assert t.measurements.loc[0, "spring_constant [N/m]"] == 0.0434937
    np.testing.assert_array_equal(t.curves[0]["height_piezo [m]"], _curve(0).height_piezo)
    assert "force [N]" in t.curves[0]
    loaded = ehd_pipeline.load(path)
    assert len(loaded) == 1 and isinstance(loaded[0], ForceCurve)
    np.testing.assert_array_equal(loaded[0].deflection, _curve(0).deflection)
    assert ehd_pipeline.load(path, spring_constant=0.1)[0].metadata["spring_constant"] == 0.1


def test_further_uncertainty_terms_are_kept_apart_from_the_statistical_error(tmp_path):
    p = Parameter(
        1.0e6,
        3e3,
        "Pa",
        vary=True,
        min=0,
        max=np.inf,
        init=3e6,
        uncertainty_terms={"discretisation": 4e3},
    )
    assert p.total_stderr == pytest.approx(5e3)
    path = write_results(tmp_path / "u.h5", analyses=[AnalysisRecord("fit", parameters={"E": p})])
    back = read_results(path).analyses["fit"].parameters["E"]
    assert back.stderr == 3e3 and dict(back.uncertainty_terms) == {"discretisation": 4e3}
    t = ehd_pipeline.read_results(path)
    assert t.parameters.loc[0, "stderr_discretisation"] == 4e3
