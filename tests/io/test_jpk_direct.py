"""Our own JPK archive reader: equal to afmformats where afmformats reads, and the 9-segment map."""

from __future__ import annotations

import warnings

import afmformats
import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.io import _jpk_direct
from tests.conftest import SHARED_AFM, shared_file

#: Every JPK file afmformats 0.18 reads (with the calibration two of them lack).
READ_BY_AFMFORMATS = {
    "fmt-jpk-fd_spot3-0192.jpk-force": {},
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map": {},
    "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data": {},
    "fmt-jpk-fd_single-modified_2023.jpk-force": {"spring_constant": 0.05},
    "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force": {},
    "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": {
        "spring_constant": 0.05,
        "sensitivity": 50e-9,
    },
    "fmt-jpk-fd_map0d_extracted.jpk-force-map": {},
    "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series": {},
    "fmt-jpk-sr_cell1-0008.jpk-force": {},
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force": {},
    "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force": {},
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map": {},
    "fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force": {},
    "fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map": {},
}
_AFM_KEYS = {"spring_constant": "spring constant", "sensitivity": "sensitivity"}


@pytest.mark.parametrize("name", sorted(READ_BY_AFMFORMATS))
def test_direct_reader_equals_afmformats(name):
    path = shared_file(name)
    ov = READ_BY_AFMFORMATS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mine = _jpk_direct.load_direct(path, ov)
        theirs = afmformats.load_data(path, meta_override={_AFM_KEYS[k]: v for k, v in ov.items()})
    assert len(mine) == len(theirs)
    styles = _jpk_direct.segment_styles(path)
    codes = np.array([_jpk_direct.STYLE_CODES[s] for s in styles])
    for a, b in zip(mine, theirs):
        k = b.metadata["spring constant"]
        assert a.metadata["spring_constant"] == pytest.approx(k, rel=1e-12)
        assert a.metadata["sensitivity"] == pytest.approx(b.metadata["sensitivity"], rel=1e-12)
        np.testing.assert_allclose(a.force, b["force"], rtol=1e-12, atol=0)
        np.testing.assert_allclose(a.height_piezo, b["height (piezo)"], rtol=1e-12, atol=0)
        if "height (measured)" in b.columns:
            np.testing.assert_allclose(
                a.height_measured, b["height (measured)"], rtol=1e-12, atol=0
            )
        np.testing.assert_allclose(a.time, b["time"], rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(a.segment, codes[np.asarray(b["segment"], int)])
        for key in (
            "position_x",
            "position_y",
            "grid_index_x",
            "grid_index_y",
            "grid_shape_x",
            "grid_size_x",
            "setpoint",
            "speed_approach",
        ):
            afm_key = key.replace("_", " ")
            if afm_key in b.metadata:
                assert a.metadata[key] == pytest.approx(b.metadata[afm_key], rel=1e-12), key


MAP9 = "map-data-2021.11.05-17.37.44.432.jpk-force-map"


@pytest.mark.slow
def test_nine_segment_map_is_read_and_labelled():
    path = shared_file(MAP9)
    with pytest.raises(BaseException, match="Could not determine|Unexpected number of segments"):
        afmformats.load_data(path)  # afmformats refuses it
    curves = ehd.load(path)
    # header: 4 x 4 grid over 5 um; per curve extend 1200, pause 1024, six modulations of
    # 2000, 2000, 4000, 4000, 1000, 4000 points, retract 1200
    assert len(curves) == 16
    assert _jpk_direct.segment_styles(path) == ("extend", "pause") + ("modulation",) * 6 + (
        "retract",
    )
    full = 0
    for c in curves:
        m = c.metadata
        counts = c.segment_counts
        # an extend stopped by the trigger records fewer than its 1200 points
        assert 100 < counts.pop(0) <= 1200 and counts == {1: 1200, 2: 1024, 3: 17000}
        full += c.segment_counts[0] == 1200
        assert m["spring_constant"] == pytest.approx(0.009727186009888375, rel=1e-15)
        assert m["sensitivity"] == pytest.approx(3.8481407868505814e-08, rel=1e-15)
        assert (m["grid_shape_x"], m["grid_shape_y"]) == (4, 4)
        assert m["grid_size_x"] == pytest.approx(5e-6)
        # segments in time order, back to back (the time column from each duration)
        assert np.all(np.diff(c.time) > 0)
        assert c.segment_counts[0] < 1200 or c.time[-1] == pytest.approx(
            0.6 + 0.5 + 0.0666667 + 3.3333333 + 0.2 + 0.6666667 + 5.0 + 2.0 + 0.6 - 0.6 / 1200,
            rel=1e-6,
        )
        # the extend approaches the sample (height decreases), the retract leaves it
        h = c.height_piezo
        assert h[c.segment == 0][-1] < h[c.segment == 0][0]
        assert h[c.segment == 1][-1] > h[c.segment == 1][0]
        assert m["setpoint"] == pytest.approx(
            1.3357704473718137 * m["sensitivity"] * m["spring_constant"], rel=1e-12
        )
    assert full >= 1
    cells = {(c.metadata["grid_index_x"], c.metadata["grid_index_y"]) for c in curves}
    assert cells == {(i, j) for i in range(4) for j in range(4)}


def test_properties_escapes():
    p = _jpk_direct.read_properties("#c\na.b=2021-11-05 17\\:37\\:32\nx=\\u00B5m\\u0020(1)\n")
    assert p == {"a.b": "2021-11-05 17:37:32", "x": "\u00b5m (1)"}


def test_missing_calibration_names_both(tmp_path):
    import zipfile

    path = shared_file("fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force")
    with pytest.raises(ehd.MissingMetadataError) as info:
        _jpk_direct.load_direct(path, {})
    assert set(info.value.keys) == {"spring_constant", "sensitivity"}
    assert zipfile.is_zipfile(path) and SHARED_AFM.is_dir()
