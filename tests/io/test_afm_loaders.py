"""The afmformats-based AFM loaders on the real shared files (values from PROVENANCE.md).

Every file goes through :func:`ehd_pipeline.load` (suffix/content dispatch),
and the numbers asserted are those PROVENANCE.md lists: curves, points per
segment and spring constant. The columns are compared with afmformats' own
reading of the same file, so the column mapping and the force ->
deflection conversion are checked against an independent path.
"""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass, field

import afmformats
import h5py
import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline import EhdError, ForceCurve, FormatError, MissingMetadataError
from ehd_pipeline.io import (
    afm_workshop,
    afmformats_hdf5,
    afmformats_tab,
    find_format,
    igor,
    jpk,
    ntmdt,
)

# NT-MDT: the DFL signal is in nA, so the sensitivity is in m/A (20 m/A: 1 nA -> 20 nm)
NTMDT_OVERRIDES = {"spring_constant": 0.1, "sensitivity": 20.0, "rate": 500.0}


@dataclass(frozen=True)
class Case:
    name: str
    fmt: str
    n_curves: int
    segments: dict
    spring_constant: float | None  # PROVENANCE value; None: not in the file
    overrides: dict = field(default_factory=dict)
    afm_override: dict = field(default_factory=dict)  # what afmformats needs to read it
    later: tuple = ()  # points per segment of curves 1, 2, ... where they differ from curve 0
    seg_map: tuple | None = None  # our segment code of afmformats' segment numbers, if not equal
    unzip: bool = False  # afmformats reads the single member of the zip, not the zip


CASES = [
    Case("fmt-jpk-fd_spot3-0192.jpk-force", "jpk", 1, {0: 2000, 1: 2000}, 0.0434937),
    # PROVENANCE.md says "24060 each" for the map, but curves 2 and 3 are shorter (afmformats
    # reads the same: 3226 and 8210 points); likewise curve 2 of the QI file has 297 + 300
    Case(
        "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
        "jpk",
        4,
        {0: 12030, 1: 12030},
        0.0154817,
        later=({0: 12030, 1: 12030}, {0: 1627, 1: 1599}, {0: 4141, 1: 4069}),
    ),
    Case(
        "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data",
        "jpk",
        4,
        {0: 300, 1: 300},
        0.0301141,
        later=({0: 300, 1: 300}, {0: 297, 1: 300}, {0: 300, 1: 300}),
    ),
    Case(
        "fmt-jpk-fd_single-modified_2023.jpk-force",
        "jpk",
        1,
        {0: 10000, 1: 10000},
        None,
        {"spring_constant": 0.05},
        {"spring constant": 0.05},
    ),
    Case("fmt-igor-fd_SiN_FD_plot.ibw", "asylum-ibw", 1, {0: 2016}, 1.1841),
    Case(
        "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv",
        "afm-workshop-csv",
        1,
        {0: 1015, 1: 1015},
        None,
        {"rate": 1000.0},
    ),
    Case(
        "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt",
        "ntmdt-txt",
        1,
        {0: 822, 1: 822},
        None,
        NTMDT_OVERRIDES,
        {"spring constant": 0.1, "sensitivity": 20.0},
    ),
    Case("fmt-hdf5-fd_version_0.13.3.h5", "afmformats-hdf5", 1, {0: 5396, 1: 2400}, 0.0223007),
    Case("fmt-tab-fd_version_0.13.3.tab", "afmformats-tab", 1, {0: 3146, 1: 882}, 0.0223007),
    # formats and protocols added for issue 9 (values: PROVENANCE.md and the file headers)
    Case(
        "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip",
        "afm-workshop-map",
        16,
        {0: 391, 1: 391},
        0.1,
        {"spring_constant": 0.1, "sensitivity": 50e-9, "rate": 1000.0},
        {"spring constant": 0.1, "sensitivity": 50e-9},
    ),
    Case(
        "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv",
        "afm-workshop-csv",
        1,
        {0: 570, 1: 570},
        0.1,
        {"spring_constant": 0.1, "sensitivity": 50e-9, "rate": 1000.0},
        {"spring constant": 0.1, "sensitivity": 50e-9},
    ),
    Case(
        "fmt-chiaro-txt_AEBP1_Indentation_002.zip",
        "chiaro-txt",
        1,
        {0: 12664, 1: 1163},
        0.019,
        unzip=True,
    ),
    # creep compliance: extend, pause at constant force, retract
    Case(
        "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force",
        "jpk",
        1,
        {0: 3000, 1: 3000, 2: 3000},
        0.061,
        seg_map=(0, 2, 1),
    ),
    # stress relaxation: the header's styles are pause, extend, pause (constant height), retract
    Case(
        "fmt-jpk-sr_cell1-0008.jpk-force",
        "jpk",
        1,
        {0: 2048, 1: 1951, 2: 256 + 7680},
        1.0677,
        seg_map=(2, 0, 2, 1),
    ),
    Case(
        "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force",
        "jpk",
        1,
        {0: 2048, 1: 2048},
        0.05,
        {"spring_constant": 0.05, "sensitivity": 50e-9},
        {"spring constant": 0.05, "sensitivity": 50e-9},
    ),
    Case("fmt-jpk-fd_map0d_extracted.jpk-force-map", "jpk", 1, {0: 12030, 1: 12030}, 0.0154817),
    Case("fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series", "jpk", 1, {0: 1000, 1: 1000}, 35.028),
    Case(
        "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map",
        "jpk",
        8,
        {0: 4649, 1: 5357},
        0.0191082,
        later=tuple({0: n, 1: 5357} for n in (4744, 5357, 5336, 5357, 5357, 5357, 5357)),
    ),
    Case(
        "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force",
        "jpk",
        1,
        {0: 16644, 1: 16292},
        0.0470851,
    ),
    Case(
        "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force",
        "jpk",
        1,
        {0: 4096, 1: 4096},
        0.0880603,
    ),
    Case("fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force", "jpk", 1, {0: 3750, 1: 3750}, 0.018),
    Case(
        "fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map", "jpk", 1, {0: 12030, 1: 12030}, 0.0154817
    ),
]
IDS = [c.fmt + ":" + c.name.split("_", 1)[1][:24] for c in CASES]


@pytest.fixture(params=CASES, ids=IDS)
def case(request, shared_afm):
    c = request.param
    return c, shared_afm(c.name)


def test_provenance_counts_units_and_bookkeeping(case):
    c, path = case
    curves = ehd.load(path, **c.overrides)
    assert len(curves) == c.n_curves
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    for i, curve in enumerate(curves):
        assert isinstance(curve, ForceCurve)
        m = curve.metadata
        assert curve.segment_counts == (c.segments if i == 0 or not c.later else c.later[i - 1])
        if c.spring_constant is not None:
            assert m["spring_constant"] == pytest.approx(c.spring_constant, rel=1e-5)
        assert m["path"] == str(path) and m["sha256"] == digest
        assert m["format"] == c.fmt and m["index"] == i
        # SI units: heights of micrometres in metres, forces of nN to uN in newtons
        for h in (curve.height_piezo, curve.height_measured):
            if h is not None:
                assert np.max(np.abs(h)) < 1e-3
                assert 1e-8 < np.ptp(h) < 1e-4
        if "spring_constant" in m:
            f = curve.force
            assert 1e-11 < np.ptp(f) < 1e-5
        dt = np.diff(curve.time)
        assert np.all(dt > 0) and np.all(dt < 0.1)
        assert 1e-8 < m["ramp_size"] < 1e-3
        # arrays are read-only
        for name, arr in curve.columns.items():
            assert not arr.flags.writeable, name
        with pytest.raises(ValueError):
            curve.height_piezo[0] = 0.0
        assert find_format(path).name == c.fmt


def _afm_path(c, path, tmp_path):
    if not c.unzip:
        return path
    import zipfile

    with zipfile.ZipFile(path) as zf:
        (member,) = zf.namelist()
        return zf.extract(member, tmp_path)


def test_columns_agree_with_afmformats(case, tmp_path):
    c, path = case
    ours = ehd.load(path, **c.overrides)
    theirs = afmformats.load_data(_afm_path(c, path, tmp_path), meta_override=dict(c.afm_override))
    assert len(ours) == len(theirs)
    for a, b in zip(ours, theirs):
        # the calibration afmformats reports is ours
        for key, afm_key in (
            ("spring_constant", "spring constant"),
            ("sensitivity", "sensitivity"),
        ):
            if afm_key in b.metadata:
                assert a.metadata[key] == pytest.approx(b.metadata[afm_key], rel=1e-12)
        for key in (
            "grid_index_x",
            "grid_index_y",
            "grid_shape_x",
            "grid_shape_y",
            "grid_size_x",
            "grid_size_y",
            "position_x",
            "position_y",
        ):
            afm_key = key.replace("_", " ")
            if afm_key in b.metadata:
                assert a.metadata[key] == pytest.approx(b.metadata[afm_key], rel=1e-12), key
        np.testing.assert_allclose(a.force, b["force"], rtol=1e-12, atol=0)
        if "height (piezo)" in b:
            np.testing.assert_array_equal(a.height_piezo, b["height (piezo)"])
            if "height (measured)" in a.metadata["extra"].get("dropped_columns", {}):
                assert a.height_measured is None  # Chiaro: it is the indentation depth
            elif "height (measured)" in b:
                np.testing.assert_array_equal(a.height_measured, b["height (measured)"])
        else:  # the only height is the z sensor's: it becomes height_piezo
            np.testing.assert_array_equal(a.height_piezo, b["height (measured)"])
            assert "height_piezo_source" in a.metadata["extra"]
        expected = np.asarray(b["segment"], int)
        if c.seg_map is not None:
            expected = np.asarray(c.seg_map)[expected]
        np.testing.assert_array_equal(a.segment, expected)
        if "time" in b:
            np.testing.assert_allclose(a.time, b["time"], rtol=0, atol=1e-12)
        else:
            assert "time_source" in a.metadata["extra"]


def test_jpk_force_is_deflection_times_spring_constant(shared_afm):
    curve = ehd.load(shared_afm("fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    m = curve.metadata
    assert "deflection" in curve.columns and "force" not in curve.columns  # stored once
    # the header's vDeflection conversion factors (see afmformats' jpk_data docstring)
    assert m["sensitivity"] == pytest.approx(7.000143623002982e-8, rel=1e-12)
    np.testing.assert_allclose(curve.force, curve.deflection * m["spring_constant"], rtol=1e-15)
    assert m["rate"] == pytest.approx(2000.0) and m["speed_approach"] == pytest.approx(5e-6)
    assert curve.time[-1] == pytest.approx(2.0 - 1 / 2000.0, rel=1e-9)


def test_grid_metadata_of_maps(shared_afm):
    for name, shape in [
        ("fmt-jpk-fd_map2x2_extracted.jpk-force-map", (10, 10)),
        ("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", (128, 128)),
    ]:
        curves = ehd.load(shared_afm(name))
        idx = {(c.metadata["grid_index_x"], c.metadata["grid_index_y"]) for c in curves}
        pos = {(c.metadata["position_x"], c.metadata["position_y"]) for c in curves}
        assert len(idx) == len(curves) == len(pos)  # every curve at its own grid point
        for c in curves:
            m = c.metadata
            assert (m["grid_shape_x"], m["grid_shape_y"]) == shape
            assert 0 <= m["grid_index_x"] < shape[0] and 0 <= m["grid_index_y"] < shape[1]
            assert 0 < m["grid_size_x"] < 1e-2 and 0 < m["grid_size_y"] < 1e-2


# -- missing metadata and overrides --------------------------------------------
def test_jpk_without_spring_constant_names_the_key_and_the_fix(shared_afm):
    path = shared_afm("fmt-jpk-fd_single-modified_2023.jpk-force")
    with pytest.raises(MissingMetadataError) as info:
        ehd.load(path)
    err = info.value
    assert err.keys == ("spring_constant",)
    msg = str(err)
    assert str(path) in msg and "spring_constant=" in msg and "--spring-constant" in msg
    assert "experiment.yaml" in msg
    assert isinstance(err, KeyError) and isinstance(err, EhdError)
    curve = ehd.load(path, spring_constant=0.05)[0]
    assert curve.metadata["spring_constant"] == 0.05
    # the header's sensitivity is still used: deflection = force / k
    np.testing.assert_allclose(curve.force, 0.05 * curve.deflection, rtol=1e-15)
    assert curve.metadata["sensitivity"] > 0


def test_jpk_overrides_rescale_force_and_deflection(shared_afm):
    path = shared_afm("fmt-jpk-fd_spot3-0192.jpk-force")
    base = ehd.load(path)[0]
    k0, s0 = base.metadata["spring_constant"], base.metadata["sensitivity"]
    k = ehd.load(path, spring_constant=2 * k0)[0]
    np.testing.assert_allclose(k.deflection, base.deflection, rtol=1e-12)
    np.testing.assert_allclose(k.force, 2 * base.force, rtol=1e-12)
    s = ehd.load(path, sensitivity=3 * s0)[0]
    np.testing.assert_allclose(s.deflection, 3 * base.deflection, rtol=1e-12)
    assert s.metadata["sensitivity"] == 3 * s0
    # None means "not given" (what the command line passes for an absent option)
    same = ehd.load(path, spring_constant=None)[0]
    assert same.metadata["spring_constant"] == k0


@pytest.mark.parametrize(
    "name",
    [
        "fmt-igor-fd_SiN_FD_plot.ibw",
        "fmt-hdf5-fd_version_0.13.3.h5",
        "fmt-tab-fd_version_0.13.3.tab",
    ],
)
def test_overrides_where_afmformats_refuses_them(shared_afm, name):
    """afmformats raises NotImplementedError for new calibrations of these; we rescale."""
    path = shared_afm(name)
    base = ehd.load(path)[0]
    k0, s0 = base.metadata["spring_constant"], base.metadata["sensitivity"]
    new = ehd.load(path, spring_constant=0.5 * k0, sensitivity=4 * s0)[0]
    np.testing.assert_allclose(new.deflection, 4 * base.deflection, rtol=1e-12)
    np.testing.assert_allclose(new.force, 2 * base.force, rtol=1e-12)
    assert new.metadata["extra"]["spring_constant_in_file"] == pytest.approx(k0)
    assert new.metadata["extra"]["sensitivity_in_file"] == pytest.approx(s0)


def test_workshop_force_in_newtons_loads_without_spring_constant(shared_afm):
    path = shared_afm("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv")
    curve = ehd.load(path, rate=1000.0)[0]
    assert "force" in curve.columns and "spring_constant" not in curve.metadata
    assert curve.missing_metadata() == ("spring_constant",)
    # Extend Force(nN) of the first row: 1276.4373 nN
    assert curve.force[0] == pytest.approx(1276.4373e-9, rel=1e-12)
    with pytest.raises(MissingMetadataError) as info:
        curve.deflection
    assert info.value.keys == ("spring_constant",) and str(path) in str(info.value)
    with pytest.raises(MissingMetadataError):
        curve.tip_position()
    withk = ehd.load(path, rate=1000.0, spring_constant=0.2)[0]
    np.testing.assert_allclose(withk.force, curve.force, rtol=1e-14)
    np.testing.assert_allclose(withk.deflection, curve.force / 0.2, rtol=1e-14)
    assert withk.metadata["time_of_day"] == "13:41:26"  # "1:41:26 PM" in the file
    assert withk.metadata["date"] == "2020-02-14"
    np.testing.assert_allclose(np.diff(withk.time), 1e-3)


def test_workshop_without_rate_loads_but_time_needs_it(shared_afm):
    path = shared_afm("fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv")
    curve = ehd.load(path)[0]  # no time base in the export: the curve loads without one
    assert "time" not in curve.columns and len(curve) == 2030
    with pytest.raises(MissingMetadataError) as info:
        curve.time
    assert info.value.keys == ("rate",) and "rate=" in str(info.value)
    assert str(path) in str(info.value)
    np.testing.assert_allclose(curve.with_metadata(rate=500.0).time[:3], [0.0, 2e-3, 4e-3])


def test_ntmdt_names_all_missing_keys_at_once(shared_afm):
    path = shared_afm(CASES[6].name)
    with pytest.raises(MissingMetadataError) as info:
        ehd.load(path)
    assert set(info.value.keys) == {"spring_constant", "sensitivity"}
    assert "m/A" in str(info.value)  # the NT-MDT sensitivity unit
    with pytest.raises(MissingMetadataError) as info:
        ehd.load(path, spring_constant=0.1)
    assert set(info.value.keys) == {"sensitivity"}
    curve = ehd.load(path, **NTMDT_OVERRIDES)[0]
    # first approach point in time order is the file's last row: -0,0006 nm, 1,1033 nA
    # (afmformats reverses the approach column); force = nA x 1e-9 x s x k
    assert curve.height_piezo[0] == pytest.approx(-0.0006e-9, abs=1e-16)
    assert curve.force[0] == pytest.approx(-1.1033e-9 * 20.0 * 0.1, rel=1e-12)
    assert curve.height_piezo[0] > curve.height_piezo[821]  # heights decrease on approach


@pytest.mark.parametrize(
    "bad",
    [
        {"spring_constant": -1.0},
        {"sensitivity": float("nan")},
        {"spring_konstant": 0.1},
        {"sha256": "x"},
        {"rate": "fast"},
    ],
)
def test_bad_overrides_are_format_errors(shared_afm, bad):
    with pytest.raises(FormatError) as info:
        ehd.load(shared_afm("fmt-jpk-fd_spot3-0192.jpk-force"), **bad)
    assert next(iter(bad)) in str(info.value)


# -- dispatch on shared suffixes and content -------------------------------------
DETECTORS = {
    "jpk": jpk.detect_jpk,
    "asylum-ibw": igor.detect_igor,
    "afm-workshop-csv": afm_workshop.detect_afm_workshop,
    "ntmdt-txt": ntmdt.detect_ntmdt,
    "afmformats-hdf5": afmformats_hdf5.detect_afmformats_hdf5,
    "afmformats-tab": afmformats_tab.detect_afmformats_tab,
}


def test_each_detector_claims_its_own_files_only(shared_afm):
    names = [c.name for c in CASES] + ["20200904_Egel4-Z1.0_00025.spm"]
    fmt_of = {c.name: c.fmt for c in CASES}
    for name in names:
        path = shared_afm(name)
        for fmt, detect in DETECTORS.items():
            assert detect(path) == (fmt_of.get(name) == fmt), (fmt, name)


@pytest.mark.slow
def test_content_sniffing_with_unknown_suffix(shared_afm, tmp_path):
    for c in CASES:
        copy = tmp_path / (c.name.replace(".", "_") + ".dat")
        shutil.copyfile(shared_afm(c.name), copy)
        assert find_format(copy).name == c.fmt
        assert len(ehd.load(copy, **c.overrides)) == c.n_curves


def test_h5_results_file_is_not_afmformats(shared_afm, tmp_path):
    ours = tmp_path / "results.h5"
    with h5py.File(ours, "w") as h5:
        h5.attrs["ehd_pipeline_schema"] = "ehd-results/1"
        h5.attrs["software"] = "afmformats"  # even so
        h5.attrs["software version"] = "0"
        h5.create_group("0")
    assert not afmformats_hdf5.detect_afmformats_hdf5(ours)
    with pytest.raises(FormatError) as info:
        afmformats_hdf5.load_afmformats_hdf5(ours)
    assert "read_results" in str(info.value)
    assert afmformats_hdf5.detect_afmformats_hdf5(shared_afm("fmt-hdf5-fd_version_0.13.3.h5"))


def test_text_that_is_not_ntmdt_or_workshop(tmp_path):
    txt = tmp_path / "four_columns.txt"
    txt.write_text("".join(f"{i}\t{i * 2}\t{i * 3}\t{i * 4}\n" for i in range(10)))
    assert not ntmdt.detect_ntmdt(txt)
    header = tmp_path / "header.txt"
    header.write_text("height\tapproach\tretract\n" + "1\t2\t3\n" * 10)
    assert not ntmdt.detect_ntmdt(header)
    csv = tmp_path / "plain.csv"
    csv.write_text("Extend Z-Sense(nm),Extend Force(nN),Retract Z-Sense(nm),Retract Force(nN)\n")
    assert not afm_workshop.detect_afm_workshop(csv)


def test_a_rewritten_jpk_file_is_read_afresh(shared_afm, tmp_path):
    """afmformats caches open zip archives by path; the loader drops the cache."""
    path = tmp_path / "curve.jpk-force"
    shutil.copyfile(shared_afm("fmt-jpk-fd_spot3-0192.jpk-force"), path)
    assert len(ehd.load(path)) == 1
    shutil.copyfile(shared_afm("fmt-jpk-fd_map2x2_extracted.jpk-force-map"), path)
    again = ehd.load(path)
    assert len(again) == 4 and again[0].segment_counts == {0: 12030, 1: 12030}


# -- headers that claim more than the file holds ---------------------------------
def test_igor_header_with_a_huge_section_is_refused_before_reading(shared_afm, tmp_path):
    """igor2 would build a struct format of that many characters (GBs of memory)."""
    data = bytearray(shared_afm("fmt-igor-fd_SiN_FD_plot.ibw").read_bytes())
    data[8:12] = (3_355_443_200).to_bytes(4, "little")  # formulaSize of a version-5 header
    bad = tmp_path / "huge.ibw"
    bad.write_bytes(bytes(data))
    with pytest.raises(FormatError) as info:
        ehd.load(bad)
    assert "exceed the file size" in str(info.value) and str(bad) in str(info.value)


def test_hdf5_dataset_claiming_more_points_than_the_file_holds(shared_afm, tmp_path):
    bad = tmp_path / "huge.h5"
    shutil.copyfile(shared_afm("fmt-hdf5-fd_version_0.13.3.h5"), bad)
    with h5py.File(bad, "a") as h5:  # a chunked dataset of 10^9 points costs a few bytes
        del h5["0/force"]
        h5["0"].create_dataset("force", shape=(10**9,), dtype="f8", chunks=(1024,))
    with pytest.raises(FormatError) as info:
        ehd.load(bad)
    assert "claims 1000000000 points" in str(info.value)
