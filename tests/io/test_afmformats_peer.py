"""afmformats' own test-suite facts, re-asserted through ``ehd.load`` on the same files.

Each test names the afmformats test it mirrors (github.com/AFM-analysis/afmformats,
``tests/``, commit 731b5ad) and asserts the same explicit numbers, translated to our
names: afmformats' ``force`` is our ``force`` [N]; ``height (piezo)`` / ``height
(measured)`` our ``height_piezo`` / ``height_measured`` (AFM Workshop and NT-MDT: the
only height, our ``height_piezo``); afmformats metadata without a key of ours are in
``metadata["extra"]`` under afmformats' name. afmformats numbers its segments per file
(stress relaxation 0 prep, 1 approach, 2 pause, 3 retract); ours are by kind (0 approach,
1 retract, 2 pause), so a pause before the approach is told from the one after by time.

Not mirrored (they test afmformats internals or files not in ../shared/data/afm):
test_fmt_jpk_basic.test_archive_cache, test_creep_compliance2 (polymergel file),
test_fmt_jpk_single raw-volt/slot/reader-API tests, test_fmt_igor.test_open_with_metadata
(U3_3 file), test_fmt_workshop issue-17 and precomputed-force files, the custom-class,
callback and HDF5-export-layout tests of test_mod_* and test_fmt.
"""

from __future__ import annotations

import math
import warnings

import afmformats
import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.errors import MissingMetadataError
from ehd_pipeline.io import find_format
from tests.conftest import shared_file


def _load(name, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ehd.load(shared_file(name) if "/" not in str(name) else name, **kw)


def _close(a, b, rtol=1e-5, atol=1e-8):  # numpy.allclose defaults, as afmformats uses
    return abs(a - b) <= atol + rtol * abs(b)


SPOT3 = "fmt-jpk-fd_spot3-0192.jpk-force"
MAP2X2 = "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
QI = "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data"
MODIFIED = "fmt-jpk-fd_single-modified_2023.jpk-force"
CC = "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force"
SR = "fmt-jpk-sr_cell1-0008.jpk-force"
WS_MAP = "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip"
WS_2018 = "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv"
WS_2020 = "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv"
CHIARO = "fmt-chiaro-txt_AEBP1_Indentation_002.zip"
NTMDT = "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt"
TAB = "fmt-tab-fd_version_0.13.3.tab"
H5 = "fmt-hdf5-fd_version_0.13.3.h5"
IGOR = "fmt-igor-fd_SiN_FD_plot.ibw"


# -- test_fmt_tab.py -------------------------------------------------------------
def test_fmt_tab__test_open_0_13_3():
    c = _load(TAB)[0]
    assert c.metadata["extra"]["imaging mode"] == "force-distance"
    assert c.force[2000] == pytest.approx(-6.7762282e-10, rel=1e-12)


def _generate_tab_file(path, point_count=None):
    """The file afmformats' generate_tab_file() writes: force, tip position, segment only.

    afmformats copies the metadata of another curve, declaring 8400 points for its 100
    rows; we refuse that as a truncated file (``point_count=8400``), so the mirrored test
    leaves the stale count out.
    """
    meta = {
        "curve id": "2016.06.15-10.18.28-00093:6",
        "date": "2016-06-15",
        "duration": 4.2,
        "enum": 0,
        "feedback mode": "contact",
        "imaging mode": "force-distance",
        "rate approach": 2000.0,
        "rate retract": 2000.0,
        "sensitivity": 9.120708714532604e-08,
        "setpoint": 6.000000000000001e-09,
        "software": "JPK",
        "spring constant": 0.02230065831827453,
        "time": "15:52:13.937",
        "z range": 2.6486991447509974e-05,
    }
    import json

    if point_count is not None:
        meta["point count"] = point_count
    lines = ["# BEGIN METADATA"] + ["# " + ln for ln in json.dumps(meta, indent=2).splitlines()]
    lines += ["# END METADATA", "# force\ttip position\tsegment"]
    lines += [f"{ii * 1e-9}\t{np.pi * ii * 1e-6}\t{ii > 50}" for ii in range(100)]
    path.write_text("\r\n".join(lines) + "\r\n")
    return path


def test_fmt_tab__test_open_simple(tmp_path):
    c = _load(_generate_tab_file(tmp_path / "simple.tab"))[0]
    assert np.sum(c.segment) == 49
    assert _close(c.force[0], 0) and _close(c.force[1], 1e-9)
    assert c.tip_position()[1] == pytest.approx(np.pi * 1e-6, rel=1e-12)
    # the base height is derived from the tip position (the file has no height column)
    assert c.height_piezo is None and "height_measured_source" in c.metadata["extra"]
    with pytest.raises(ehd.FormatError, match="point count"):
        _load(_generate_tab_file(tmp_path / "stale.tab", point_count=8400))


def _export(tmp_path, fmt):
    fdat = afmformats.load_data(shared_file(SPOT3), modality="force-distance")[0]
    path = tmp_path / f"spot3.{'tab' if fmt == 'tab' else 'h5'}"
    fdat.export_data(path, metadata=True, fmt=fmt)
    return path


@pytest.mark.parametrize("fmt", ["tab", "hdf5"])
def test_fmt_tab_and_hdf5__test_save_open_with_metadata(tmp_path, fmt):
    """test_fmt_tab/test_fmt_hdf5 test_save_open_with_metadata: the export reads back the same."""
    ours = _load(_export(tmp_path, fmt))[0]
    jpk = _load(SPOT3)[0]
    for key in (
        "spring_constant",
        "sensitivity",
        "setpoint",
        "speed_approach",
        "date",
        "time_of_day",
        "position_x",
        "position_y",
    ):
        assert ours.metadata[key] == jpk.metadata[key], key
    # the .tab export keeps 8 significant digits; the HDF5 export is exact
    rtol = 1e-7 if fmt == "tab" else 0
    for col in ("force", "height_piezo", "height_measured", "segment"):
        np.testing.assert_allclose(ours[col], jpk[col], rtol=rtol, atol=0)


# -- test_fmt_hdf5.py ------------------------------------------------------------
def test_fmt_hdf5__test_open_0_13_3():
    c = _load(H5)[0]
    assert c.metadata["extra"]["imaging mode"] == "force-distance"
    assert c.force[2000] == pytest.approx(-7.038311459845539e-10, rel=1e-12)


def test_fmt_hdf5__test_hdf5_metadata_contains(tmp_path):
    assert "force" in _load(_export(tmp_path, "hdf5"))[0].available_columns


def test_measured_height_only_tab(tmp_path):
    """Not an afmformats test: a .tab holding only 'height (measured)' loads; analysis uses it."""
    src = shared_file(TAB).read_text().splitlines()
    out = []
    for line in src:
        if line.startswith("# force\t"):
            line = "# force\theight (measured)\tsegment\ttime" + line.split("\ttime", 1)[1]
        elif line and not line.startswith("#"):
            f, hm, _hp, rest = line.split("\t", 3)
            line = "\t".join((f, hm, rest))
        out.append(line)
    p = tmp_path / "measured_only.tab"
    p.write_text("\n".join(out) + "\n")
    c = _load(p)[0]
    ref = _load(TAB)[0]
    assert c.height_piezo is None
    np.testing.assert_array_equal(c.height_measured, ref.height_measured)
    np.testing.assert_array_equal(c.tip_position(), ref.tip_position("measured"))
    # the analysis runs on the measured height: the full default pipeline, same result
    from ehd_pipeline.analysis.stages import run_pipeline

    a, b = run_pipeline(c), run_pipeline(ref)
    np.testing.assert_array_equal(a.height, b.height)
    np.testing.assert_allclose(a.separation, b.separation, rtol=0, atol=0)


# -- test_fmt_workshop.py --------------------------------------------------------
K, SENS = 20, 0.01e-6


def test_fmt_workshop__test_map_grid():
    curves = _load(WS_MAP, spring_constant=K, sensitivity=SENS)
    assert (curves[0].metadata["grid_shape_x"], curves[0].metadata["grid_shape_y"]) == (4, 4)
    m = curves[1].metadata
    assert m["grid_size_x"] == 2.533333333333333e-05 and m["grid_size_y"] == 2.533333333333333e-05
    assert (m["grid_index_x"], m["grid_index_y"]) == (1, 0)
    assert m["position_x"] == 7.333333333333332e-06 and m["position_y"] == 2e-6
    assert m["grid_shape_x"] == 4 and m["grid_shape_y"] == 4
    assert m["extra"]["grid center x"] == 1.05e-05
    assert m["extra"]["grid center y"] == 1.1499999999999998e-05


def test_fmt_workshop__test_map_open():
    curves = _load(WS_MAP, spring_constant=K, sensitivity=SENS)
    assert len(curves) == 16
    offset = 13761.9288
    for ii, c in enumerate(curves):
        assert c.height_piezo[0] == -(offset + ii) * 1e-9
    assert curves[0].height_piezo[0] != curves[1].height_piezo[0]
    assert _close(curves[0].force[0], 0.6875 * SENS * K)


def test_fmt_workshop__test_missing_sens():
    with pytest.raises(MissingMetadataError):
        _load(WS_2018)


def test_fmt_workshop__test_single_conversion():
    c = _load(WS_2018, spring_constant=K, sensitivity=SENS)[0]
    assert c.metadata["spring_constant"] == K
    assert "force" in c.available_columns
    assert _close(c.force[0], 0.6861 * SENS * K)


def test_fmt_workshop__test_single_open():
    c = _load(WS_2020)[0]
    assert "force" in c.available_columns
    assert _close(c.force[0], 1276.4373e-9)
    assert c.metadata["date"] == "2020-02-14" and c.metadata["time_of_day"] == "13:41:26"


# -- test_fmt_chiaro_txt.py (afmformats reads the unzipped .txt; we read the zip) --
def test_fmt_chiaro_txt__test_chairo_txt_open_check_data():
    c = _load(CHIARO)[0]
    assert c.metadata["extra"]["imaging mode"] == "force-distance"
    assert c.force[2000] == pytest.approx(9.399999999999999e-11, rel=1e-12)


def test_fmt_chiaro_txt__test_chairo_txt_detect():
    assert find_format(shared_file(CHIARO)).name == "chiaro-txt"


def test_fmt_chiaro_txt__test_chairo_txt_data_columns():
    c = _load(CHIARO)[0]
    for col in ("force", "height_piezo", "time", "segment", "tip_position"):
        assert col in c.available_columns
    # afmformats' "height (measured)" is the export's Indentation column, not a height:
    # dropped (io/chiaro.py; tests/io/test_chiaro.py)
    assert "height_measured" not in c.available_columns
    assert "height (measured)" in c.metadata["extra"]["dropped_columns"]


def test_fmt_chiaro_txt__test_chairo_txt_metadata():
    m = _load(CHIARO)[0].metadata
    for key in ("date", "spring_constant", "time_of_day", "speed_approach", "speed_retract"):
        assert key in m
    assert "duration" in m["extra"]
    assert m["speed_approach"] == pytest.approx(7e-6)  # "Piezo speed (um/s) 7.000", in m/s


def test_fmt_chiaro_txt__test_chiaro_txt_segments():
    c = _load(CHIARO)[0]
    assert c.force.size == 13827
    assert np.sum(c.segment == 0) == np.argmax(c.force) + 1


# -- test_fmt_jpk_basic.py -------------------------------------------------------
def test_fmt_jpk_basic__test_creep_compliance1():
    c = _load(CC)[0]
    assert _close(c.metadata["extra"]["duration intermediate"], 3, rtol=1e-12, atol=0)
    assert np.sum(c.segment == 2) / c.metadata["rate"] == pytest.approx(3.0, rel=1e-12)


@pytest.mark.parametrize(
    "name", [SPOT3, MAP2X2, "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force"]
)
def test_fmt_jpk_basic__test_detect_jpk(name):
    assert find_format(shared_file(name)).name == "jpk"


def test_fmt_jpk_basic__test_get_z_range():
    assert _close(_load(SPOT3)[0].metadata["ramp_size"], 4.280850000996709e-06, rtol=1e-6, atol=0)


def test_fmt_jpk_basic__test_load_jpk_map():
    curves = _load(MAP2X2)
    assert len(curves) == 4
    ds, ds2 = curves[2], curves[3]
    assert ds.metadata["extra"]["enum"] == 2
    assert _close(ds.metadata["extra"]["duration"], 1.6089775561097257)
    assert _close(ds.force[0], -5.8540192943834714e-10)
    assert _close(ds.height_measured[0], 0.0001001727719556085)
    assert ds.metadata["extra"]["curve id"] != ds2.metadata["extra"]["curve id"]
    assert ds.metadata["extra"]["session id"] == ds2.metadata["extra"]["session id"]


def test_fmt_jpk_basic__test_load_jpk_map_modify_metadata():
    init_force = -5.8540192943834714e-10
    ds = _load(MAP2X2)[2]
    assert _close(ds.force[0], init_force)
    old_k = ds.metadata["spring_constant"]
    assert not _close(old_k, 10)
    ds2 = _load(MAP2X2, spring_constant=10)[2]
    assert _close(ds2.force[0], init_force / old_k * 10)


def test_fmt_jpk_basic__test_load_jpk_simple_and_piezo():
    ds = _load(SPOT3)[0]
    assert ds.metadata["extra"]["enum"] == 0
    assert _close(ds.height_measured[0], 2.2815672438768612e-05)
    assert _close(ds.height_piezo[0], 2.878322343068329e-05)


# -- test_fmt_jpk_map.py ---------------------------------------------------------
def test_fmt_jpk_map__test_open_jpk_map():
    c = _load("fmt-jpk-fd_map0d_extracted.jpk-force-map")[0]
    assert _close(c.force[0], -4.7426862623854873e-10)
    assert _close(c.height_measured[0], 7.0554296897149161e-05)


def test_fmt_jpk_map__test_open_jpk_map_enum_and_map2():
    curves = _load(MAP2X2)
    assert [c.metadata["extra"]["enum"] for c in curves] == [0, 1, 2, 3]
    assert _close(curves[2].force[0], -5.8540192943834714e-10)
    assert _close(curves[2].height_measured[0], 0.0001001727719556085)
    assert [c.metadata["grid_index_x"] for c in curves] == [0, 9, 9, 0]


# -- test_fmt_jpk_qi.py ----------------------------------------------------------
def test_fmt_jpk_qi__test_open_jpk_qi():
    c = _load(QI)[0]
    assert _close(c.force[0], -1.269014596090597e-10)
    assert _close(c.height_measured[0], 4.716154783699957e-06)


def test_fmt_jpk_qi__test_open_jpk_map_enum_and_map2():
    curves = _load(QI)
    assert len(curves) == 4
    assert [c.metadata["extra"]["enum"] for c in curves] == [0, 1, 2, 3]
    assert [c.metadata["grid_index_x"] for c in curves] == [0, 1, 2, 3]
    assert curves[1].metadata["grid_index_y"] == 0
    assert curves[3].metadata["instrument"] == "JPK01496-H-18-0132"
    assert curves[3].metadata["extra"]["software version"] == "6.1.157"


# -- test_fmt_jpk_single.py ------------------------------------------------------
def test_fmt_jpk_single__test_open_jpk_conversion():
    c = _load(SPOT3)[0]
    assert c.force[0] == pytest.approx(-5.145579192349918e-10, rel=1e-12)
    assert c.height_piezo[0] == pytest.approx(2.8783223430683289e-05, rel=1e-12)
    assert c.height_measured[0] == pytest.approx(2.2815672438768612e-05, rel=1e-12)


def test_fmt_jpk_single__test_open_jpk_calibration():
    with pytest.raises(MissingMetadataError, match="sensitivity"):
        _load("fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force")


def test_fmt_jpk_single__test_get_time():
    c = _load(SPOT3)[0]
    t1, t2 = c.time[c.segment == 0], c.time[c.segment == 1]
    d1 = t1.size / c.metadata["rate"]
    assert _close(d1, t2[0])
    assert np.all(t1 < d1) and np.all(t2 < d1 + t2.size / c.metadata["rate"])
    assert c.metadata["extra"]["point count"] == t1.size + t2.size


def test_fmt_jpk_single__test_meta():
    assert _load(SPOT3)[0].metadata["spring_constant"] == 0.043493666407368466


def test_fmt_jpk_single__test_meta_missing():
    with pytest.raises(MissingMetadataError, match="spring_constant"):
        _load(MODIFIED)
    c = _load(MODIFIED, spring_constant=12)[0]
    assert c.metadata["spring_constant"] == 12
    assert _close(c.force[0], -5.261711536426128e-07, atol=1e-12)


def test_fmt_jpk_single__test_load_jpk():
    curves = _load(SPOT3)
    assert curves[0].metadata["extra"]["imaging mode"] == "force-distance"
    assert len(curves) == 1 and sorted(curves[0].segment_counts) == [0, 1]


def test_fmt_jpk_single__test_load_jpk_with_own_metadata():
    with pytest.warns(ehd.errors.PlausibilityWarning):  # 0.05 m/V: a sensitivity 1e6 x usual
        c = ehd.load(shared_file(MODIFIED), spring_constant=10, sensitivity=0.05)[0]
    assert _close(c.force[0], -0.2454449015321114)


# -- test_fmt_igor.py / test_fmt_ntmdt_txt.py ------------------------------------
def test_fmt_igor__test_open_issue_8():
    assert _load(IGOR)[0].metadata["time_of_day"] == "10:47:31"


def test_fmt_ntmdt_txt__test_detect():
    assert find_format(shared_file(NTMDT)).name == "ntmdt-txt"


def test_fmt_ntmdt_txt__test_open_simple():
    c = _load(NTMDT, spring_constant=0.055, sensitivity=61)[0]
    assert c.force.size == 1644
    assert np.sum(c.segment == 0) == np.argmax(c.force) + 1


# -- test_mod_*.py ---------------------------------------------------------------
def test_mod_force_distance__test_segment():
    c = _load(SPOT3)[0]
    assert c.segment_counts == {0: 2000, 1: 2000}
    assert np.all(c.segment[:2000] == 0) and np.all(c.segment[2000:] == 1)


def test_mod_creep_compliance__test_segment():
    c = _load(CC)[0]
    # afmformats: appr 0, intr 1, retr 2 -> ours approach 0, pause 2, retract 1, in that order
    np.testing.assert_array_equal(c.segment, np.repeat([0, 2, 1], 3000))


def _sr_parts(c):
    pause = c.segment == 2
    t_app = c.time[c.segment == 0][0]
    return {
        "prep": pause & (c.time < t_app),
        "appr": c.segment == 0,
        "intr": pause & (c.time > t_app),
        "retr": c.segment == 1,
    }


def test_mod_stress_relaxation__test_segment():
    c = _load(SR)[0]
    parts = _sr_parts(c)
    assert {k: int(v.sum()) for k, v in parts.items()} == {
        "prep": 256,
        "appr": 2048,
        "intr": 7680,
        "retr": 1951,
    }
    order = [c.time[v][0] for v in parts.values()]
    assert order == sorted(order)


def test_mod_stress_relaxation__test_data_content():
    c = _load(SR)[0]
    p = _sr_parts(c)
    f, t = c.force, c.time
    for part, force, time in (
        ("prep", -1.1667527118459774e-07, 0.498046875),
        ("appr", 1.2185861117864535e-08, 1.499755859375),
        ("intr", 2.3613889957445826e-08, 16.998046875),
        ("retr", -1.4864363676098427e-07, 32.47607421875),
    ):
        assert np.mean(f[p[part]]) == pytest.approx(force, rel=1e-12, abs=0), part
        assert np.mean(t[p[part]]) == pytest.approx(time, rel=1e-12, abs=0), part
    assert t[p["retr"]][20] == pytest.approx(32.009765625, rel=1e-12)
    assert f[p["appr"]][1] == pytest.approx(-1.1663463779185065e-07, rel=1e-12)


# -- test_afm_qmap.py (the map's coordinates) ------------------------------------
def test_afm_qmap__test_get_coords_and_shape():
    curves = _load(MAP2X2)
    px = [(c.metadata["grid_index_x"], c.metadata["grid_index_y"]) for c in curves]
    assert px == [(0, 0), (9, 0), (9, 9), (0, 9)]
    um = [(c.metadata["position_x"] * 1e6, c.metadata["position_y"] * 1e6) for c in curves]
    ref = [
        (31.972656250000004, -753.5351562500001),
        (571.8359375000001, -753.90625),
        (571.8359375000001, -213.73046875000003),
        (31.855468750000004, -213.73046875000003),
    ]
    for (x, y), (rx, ry) in zip(um, ref):
        assert x == pytest.approx(rx, rel=1e-12) and y == pytest.approx(ry, rel=1e-12)
    m = curves[0].metadata
    assert (m["grid_shape_x"], m["grid_shape_y"]) == (10, 10)
    cx, cy = m["extra"]["grid center x"], m["extra"]["grid center y"]
    extent = [
        (cx - m["grid_size_x"] / 2) * 1e6,
        (cx + m["grid_size_x"] / 2) * 1e6,
        (cy - m["grid_size_y"] / 2) * 1e6,
        (cy + m["grid_size_y"] / 2) * 1e6,
    ]
    np.testing.assert_allclose(
        extent, [1.97265625, 601.97265625, -783.53515625, -183.53515625000006], rtol=1e-12
    )


# -- test_fmt.py -----------------------------------------------------------------
@pytest.mark.parametrize(
    "name",
    [
        SPOT3,
        MAP2X2,
        QI,
        MODIFIED,
        IGOR,
        WS_2018,
        WS_2020,
        WS_MAP,
        NTMDT,
        TAB,
        H5,
        "fmt-jpk-fd_map0d_extracted.jpk-force-map",
        "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series",
        "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force",
    ],
)
def test_fmt__test_load_force_distance_modality(name):
    try:
        curves = _load(name)
    except MissingMetadataError:
        curves = _load(name, spring_constant=20, sensitivity=0.01e-6)
    for c in curves:
        assert c.metadata["extra"].get("imaging mode", "force-distance") == "force-distance"
        assert set(c.segment_counts) <= {0, 1}


def test_fmt__test_load_creep_compliance_modality():
    c = _load(CC)[0]
    assert c.metadata["extra"]["imaging mode"] == "creep-compliance"
    assert math.isclose(c.metadata["spring_constant"], 0.061, rel_tol=1e-12)


def test_measured_height_only_round_trips_through_our_text_format(tmp_path):
    """Not an afmformats test: a measured-height-only curve written by write_text reads back."""
    from ehd_pipeline.io.text import write_text

    c = _load(_generate_tab_file(tmp_path / "simple.tab"))[0].with_metadata(rate=2000.0)
    c = c.replace_columns(time=np.arange(len(c)) / 2000.0)
    out = write_text([c], tmp_path / "back.csv")
    back = _load(out)[0]
    assert back.height_piezo is None
    np.testing.assert_allclose(back.height_measured, c.height_measured, rtol=1e-12)
    np.testing.assert_allclose(back.deflection, c.deflection, rtol=1e-12)
