"""Generic delimited-text format: specification examples, round trips, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.data import ForceCurve
from ehd_pipeline.errors import FormatError, MissingMetadataError
from ehd_pipeline.io import text


def _curve(n=50, index=0, k=0.05, force=False, measured=False):
    t = np.linspace(0, 0.1, n)
    z = np.concatenate([np.linspace(2e-6, 0, n // 2), np.linspace(0, 2e-6, n - n // 2)])
    d = np.maximum(0, 0.5e-6 - z) * 0.1 + 1e-10 * np.sin(37 * t)
    cols = {
        "time": t,
        "height_piezo": z,
        "segment": np.r_[np.zeros(n // 2), np.ones(n - n // 2)].astype(int),
    }
    if force:
        cols["force"] = d * k
    else:
        cols["deflection"] = d
    if measured:
        cols["height_measured"] = z * 1.01 + 3e-9
    return ForceCurve(
        cols,
        {
            "spring_constant": k,
            "index": index,
            "instrument": "test rig",
            "speed_approach": 2e-5,
            "grid_index_x": 3,
        },
    )


SPEC_EXAMPLE = """\
# spring_constant: 0.05 N/m
# sensitivity: 40 [nm/V]
# instrument: home-built colloid-probe AFM
# operator: A. N. Other
time [ms], height_piezo [um], deflection [nm], segment
0.0, 1.5, 0.02, approach
0.5, 1.499, 0.01, approach
1.0, 1.498, 0.05, retract
"""


def test_spec_example(tmp_path):
    p = tmp_path / "example.csv"
    p.write_text(SPEC_EXAMPLE)
    assert text.detect_text(p)
    (c,) = text.load_text(p)
    np.testing.assert_allclose(c.time, [0, 0.5e-3, 1e-3])
    np.testing.assert_allclose(c.height_piezo, [1.5e-6, 1.499e-6, 1.498e-6])
    np.testing.assert_allclose(c.deflection, [0.02e-9, 0.01e-9, 0.05e-9])
    np.testing.assert_allclose(c.force, 0.05 * np.array([0.02e-9, 0.01e-9, 0.05e-9]))
    assert list(c.segment) == [0, 0, 1]
    assert c.metadata["sensitivity"] == pytest.approx(40e-9)
    assert c.metadata["instrument"] == "home-built colloid-probe AFM"
    assert c.metadata["extra"]["operator"] == "A. N. Other"
    assert c.metadata["format"] == "ehd-text" and c.metadata["index"] == 0


def test_volts_with_sensitivity_and_tabs(tmp_path):
    p = tmp_path / "volts.tsv"
    p.write_text(
        "# spring_constant: 50 pN/nm\n"
        "time [s]\theight_piezo [nm]\tdeflection [mV]\n0\t10\t100\n1\t5\t200\n"
    )
    (c,) = text.load_text(p, sensitivity=30e-9)
    np.testing.assert_allclose(c.deflection, [0.1 * 30e-9, 0.2 * 30e-9])
    assert c.metadata["spring_constant"] == pytest.approx(0.05)
    assert list(c.segment) == [0, 0]  # no segment column: all approach
    # without the sensitivity both missing keys are named at once
    q = tmp_path / "volts2.csv"
    q.write_text("time [s],height_piezo [nm],deflection [V]\n0,10,0.1\n")
    with pytest.raises(MissingMetadataError) as err:
        text.load_text(q)
    assert set(err.value.keys) == {"spring_constant", "sensitivity"} and "volts2.csv" in str(
        err.value
    )


@pytest.mark.parametrize("kw", [dict(), dict(force=True), dict(measured=True)])
@pytest.mark.parametrize("suffix", [".csv", ".tsv", ".txt"])
def test_round_trip(tmp_path, kw, suffix):
    c = _curve(**kw)
    p = text.write_text(c, tmp_path / f"rt{suffix}")
    assert text.detect_text(p)
    (r,) = text.load_text(p)
    assert set(r.columns) == set(c.columns)
    for name in c.columns:
        np.testing.assert_allclose(r.columns[name], c.columns[name], rtol=1e-13, atol=0)
    for key in ("spring_constant", "instrument", "speed_approach", "grid_index_x"):
        assert (
            r.metadata[key] == pytest.approx(c.metadata[key], rel=1e-15)
            if isinstance(c.metadata[key], float)
            else r.metadata[key] == c.metadata[key]
        )


def test_round_trip_units_and_several_curves(tmp_path):
    curves = [_curve(index=7), _curve(index=9, n=31)]
    p = text.write_text(curves, tmp_path / "two.csv", length_unit="um", force_unit="pN")
    r = text.load_text(p)
    assert [x.metadata["index"] for x in r] == [7, 9]
    for a, b in zip(r, curves):
        np.testing.assert_allclose(a.deflection, b.deflection, rtol=1e-13)
        np.testing.assert_allclose(a.height_piezo, b.height_piezo, rtol=1e-13)


def test_blank_line_separated_curves(tmp_path):
    p = tmp_path / "blocks.csv"
    p.write_text(
        "# spring_constant: 0.1\ntime [s],height_piezo [m],force [nN]\n"
        "0,1e-6,0\n1,0.5e-6,1\n\n\n0,1e-6,0\n1,0.4e-6,2\n2,0.3e-6,3\n"
    )
    r = text.load_text(p)
    assert [len(x) for x in r] == [2, 3] and [x.metadata["index"] for x in r] == [0, 1]
    np.testing.assert_allclose(r[1].force, [0, 2e-9, 3e-9])


@pytest.mark.parametrize(
    "body, match",
    [
        (
            "time [s],height_piezo [furlong],deflection [nm]\n0,1,2\n",
            r"height_piezo.*furlong.*allowed: .*nm",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm],colour\n0,1,2,3\n",
            r"unknown column.*colour.*allowed",
        ),
        ("time [s],deflection [nm]\n0,1\n", r"missing column.*height_piezo"),
        ("time [s],height_piezo [nm]\n0,1\n", r"missing column.*deflection or force"),
        (
            "time [s],height_piezo [nm],deflection [nm],force [nN]\n0,1,2,3\n",
            r"deflection or force",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm]\n0,1,2\n1,2\n",
            r"line 4: 2 values.*3 columns",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm]\n0,1,2\n1,2,nan\n",
            r"line 4.*deflection.*non-finite",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm]\n0,1,2\n1,inf,3\n",
            r"line 4.*height_piezo.*non-finite",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm]\n0,1,2\n1,,3\n",
            r"line 4.*height_piezo.*non-finite",
        ),
        (
            "time [s],height_piezo [nm],deflection [nm]\n0,1,2\n1,abc,3\n",
            r"line 4.*height_piezo.*not a number",
        ),
        ("time [s],height_piezo [nm],deflection [nm]\n1,1,2\n0,2,3\n", r"line 4.*time decreases"),
        (
            "time [s],height_piezo [nm],deflection [nm],segment\n0,1,2,sideways\n",
            r"segment.*sideways.*allowed",
        ),
        ("time [s],height_piezo [nm],deflection [nm]\n", r"no data rows"),
        ("time,height_piezo [nm],deflection [nm]\n0,1,2\n", r"'time'.*no unit"),
        (
            "time [s],height_piezo [nm],deflection [nm],segment [s]\n0,1,2,0\n",
            r"segment.*takes no unit",
        ),
        ("time [s],height_piezo [nm],deflection [nm],time [ms]\n0,1,2,0\n", r"more than once"),
        ("# a comment only\n", r"no header line"),
    ],
)
def test_bad_inputs(tmp_path, body, match):
    p = tmp_path / "bad.csv"
    p.write_text("# spring_constant: 0.05 N/m\n" + body)
    with pytest.raises(FormatError, match=match) as err:
        text.load_text(p)
    assert "bad.csv" in str(err.value)


def test_bad_metadata_unit(tmp_path):
    p = tmp_path / "meta.csv"
    p.write_text(
        "# spring_constant: 0.05 N/furlong\ntime [s],height_piezo [nm],force [nN]\n0,1,2\n"
    )
    with pytest.raises(
        FormatError, match=r"meta\.csv.*line 1.*spring_constant.*N/furlong.*allowed"
    ):
        text.load_text(p)


def test_missing_spring_constant_and_override(tmp_path):
    p = tmp_path / "nok.csv"
    p.write_text("time [s],height_piezo [nm],deflection [nm]\n0,1,2\n")
    with pytest.raises(MissingMetadataError, match="nok.csv.*spring_constant"):
        text.load_text(p)
    (c,) = text.load_text(p, spring_constant=0.2)
    assert c.force[0] == pytest.approx(0.2 * 2e-9)


def test_empty_and_binary_files(tmp_path):
    e = tmp_path / "empty.csv"
    e.write_bytes(b"")
    assert not text.detect_text(e)
    with pytest.raises(FormatError, match="empty.csv"):
        text.load_text(e)
    b = tmp_path / "binary.txt"
    b.write_bytes(b"\xff\xfe\x00\x01" * 10)
    assert not text.detect_text(b)
    with pytest.raises(FormatError, match="binary.txt.*UTF-8"):
        text.load_text(b)


def test_truncated_file(tmp_path):
    p = text.write_text(_curve(), tmp_path / "full.csv")
    data = p.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(data[: len(data) - 7])  # the last row loses its last cells
    with pytest.raises(FormatError, match=r"cut\.csv.*values, but the header names"):
        text.load_text(cut)


def test_detect_rejects_other_csv(tmp_path):
    p = tmp_path / "other.csv"
    p.write_text("x,y\n1,2\n")
    assert not text.detect_text(p)
    q = tmp_path / "sfa.csv"
    q.write_text("t [s],r [um],h [nm]\n0,0,1\n")
    assert not text.detect_text(q)


def test_inputs_not_mutated(tmp_path):
    c = _curve()
    before = {k: v.copy() for k, v in c.columns.items()}
    text.write_text(c, tmp_path / "x.csv", length_unit="um")
    for k in before:
        np.testing.assert_array_equal(c.columns[k], before[k])


from hypothesis import given, settings, strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

_finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(1, 40),
    data=st.data(),
    unit=st.sampled_from(["nm", "um", "m", "pm"]),
    tsv=st.booleans(),
)
def test_round_trip_property(tmp_path_factory, n, data, unit, tsv):
    t = np.cumsum(data.draw(hnp.arrays(np.float64, n, elements=st.floats(0, 1))))
    z = data.draw(hnp.arrays(np.float64, n, elements=_finite)) * 1e-6
    d = data.draw(hnp.arrays(np.float64, n, elements=_finite)) * 1e-9
    seg = data.draw(hnp.arrays(np.int8, n, elements=st.integers(0, 3)))
    c = ForceCurve(
        {"time": t, "height_piezo": z, "deflection": d, "segment": seg}, {"spring_constant": 0.05}
    )
    p = tmp_path_factory.mktemp("rt") / ("c.tsv" if tsv else "c.csv")
    (r,) = text.load_text(text.write_text(c, p, length_unit=unit))
    np.testing.assert_array_equal(r.segment, seg)
    np.testing.assert_array_equal(r.time, t)
    for name in ("height_piezo", "deflection"):
        np.testing.assert_allclose(r.columns[name], c.columns[name], rtol=1e-14, atol=1e-300)
