"""The data model: validation, immutability, derived columns, sign convention."""

import numpy as np
import pytest

from ehd_pipeline import EhdError, FilmProfiles, ForceCurve, FormatError, MissingMetadataError


def _curve(**meta):
    n = 10
    cols = {
        "time": np.arange(n) * 1e-3,
        "height_piezo": np.linspace(2e-6, 1e-6, n),
        "deflection": np.linspace(0, 1e-8, n),
        "segment": np.zeros(n, int),
    }
    return ForceCurve(cols, {"spring_constant": 0.1, **meta}), cols


def test_force_is_derived_from_deflection_and_arrays_are_read_only():
    curve, cols = _curve()
    np.testing.assert_allclose(curve.force, 0.1 * cols["deflection"])
    with pytest.raises(ValueError):
        curve.time[0] = 5.0
    cols["time"][0] = 99.0  # the caller's array is copied, not shared
    assert curve.time[0] == 0.0


def test_tip_position_is_height_plus_deflection():
    curve, cols = _curve()
    np.testing.assert_allclose(curve.tip_position(), cols["height_piezo"] + cols["deflection"])


def test_missing_spring_constant_names_the_key():
    n = 4
    curve = ForceCurve(
        {
            "time": np.arange(n),
            "height_piezo": np.ones(n),
            "deflection": np.zeros(n),
            "segment": np.zeros(n),
        },
        {"path": "x.jpk-force"},
    )
    with pytest.raises(MissingMetadataError) as info:
        curve.force
    assert info.value.keys == ("spring_constant",)
    assert "x.jpk-force" in str(info.value) and "spring_constant=" in str(info.value)
    assert isinstance(info.value, KeyError) and isinstance(info.value, EhdError)


@pytest.mark.parametrize("bad", ["nan", "length", "time", "both"])
def test_bad_columns_are_format_errors(bad):
    n = 5
    cols = {
        "time": np.arange(n, dtype=float),
        "height_piezo": np.ones(n),
        "deflection": np.zeros(n),
        "segment": np.zeros(n),
    }
    if bad == "nan":
        cols["deflection"][2] = np.nan
    elif bad == "length":
        cols["deflection"] = np.zeros(n + 1)
    elif bad == "time":
        cols["time"][3] = 0.0
    else:
        cols["force"] = np.zeros(n)
    with pytest.raises(FormatError):
        ForceCurve(cols, {"spring_constant": 1.0})


def test_with_metadata_returns_a_new_curve():
    curve, _ = _curve()
    other = curve.with_metadata(spring_constant=0.2)
    assert curve.metadata["spring_constant"] == 0.1
    assert other.metadata["spring_constant"] == 0.2
    with pytest.raises(FormatError):
        curve.with_metadata(spring_konstant=0.2)


def test_film_profiles_shape_checks():
    r = np.linspace(0, 1e-5, 4)
    t = np.array([0.0, 1.0])
    h = np.full((2, 4), 1e-7)
    fp = FilmProfiles(r, t, h, metadata={"radius_of_curvature": 0.02})
    np.testing.assert_allclose(fp.central_thickness, [1e-7, 1e-7])
    with pytest.raises(FormatError):
        FilmProfiles(r, t, h.T)
    with pytest.raises(FormatError):
        FilmProfiles(r[::-1], t, h)


# -- validating converters: out-of-range or non-integral values are errors, never cast ------
def _columns(segment):
    n = len(segment)
    return {
        "time": np.arange(n) * 1e-3,
        "height_piezo": np.linspace(2e-6, 1e-6, n),
        "deflection": np.zeros(n),
        "segment": segment,
    }


@pytest.mark.parametrize(
    "segment,message",
    [
        (
            np.array([0, 0, 200, 1]),
            r"0-127 \(stored as int8\); point 2 is 200",
        ),  # int8 would wrap to -56
        ([0, 200, 1], r"0-127 \(stored as int8\); point 1 is 200"),  # a list: no bare OverflowError
        (np.array([0.0, 1.9, 1.0]), "integer codes; point 1 is 1.9"),  # a cast would truncate to 1
        (np.array([0.0, np.nan]), "integer codes; point 1 is nan"),
        (np.array([0, -1, 1]), "point 1 is -1"),
        (np.array(["approach", "retract"]), "integer codes 0-127"),
        ([0, None, 1], "integer codes 0-127"),
    ],
)
def test_segment_codes_are_validated_not_cast(segment, message):
    with pytest.raises(FormatError, match=message) as info:
        ForceCurve(_columns(segment), {"path": "s.txt"})
    assert "column 'segment'" in str(info.value) and "s.txt" in str(info.value)


def test_integral_segment_codes_of_any_numeric_type_are_kept():
    for seg in (
        [0, 1, 127],
        np.array([0.0, 1.0, 127.0]),
        np.array([0, 1, 127], np.uint8),
        np.array([False, True, True]),
    ):
        curve = ForceCurve(_columns(seg))
        assert curve.segment.dtype == np.int8
        np.testing.assert_array_equal(curve.segment, np.asarray(seg, dtype=np.int64))


def test_a_non_numeric_column_is_a_format_error_naming_it():
    cols = _columns([0, 0])
    cols["height_piezo"] = ["1e-6", "tall"]
    with pytest.raises(FormatError, match="column 'height_piezo' must hold numbers"):
        ForceCurve(cols)


@pytest.mark.parametrize(
    "value,message",
    [
        (2.7, "must be an integer, got 2.7"),  # int() would truncate to 2
        ("x", "must be an integer, got 'x'"),  # int() would raise a bare ValueError
        (float("nan"), "must be an integer, got nan"),
        (True, "must be an integer, got True"),
        ([1], r"must be an integer, got \[1\]"),
        (-1, "must be >= 0"),
    ],
)
def test_integer_metadata_are_validated_not_truncated(value, message):
    with pytest.raises(FormatError, match=message) as info:
        ForceCurve(_columns([0, 0]), {"path": "m.txt", "index": value})
    assert "'index'" in str(info.value) and "m.txt" in str(info.value)
    with pytest.raises(FormatError, match="'grid_shape_x'"):
        FilmProfiles(r=[0.0, 1e-6], t=[0.0], h=[[1e-9, 2e-9]], metadata={"grid_shape_x": value})


def test_integral_metadata_of_any_type_become_int():
    for value in (3, np.int64(3), 3.0, np.float32(3.0), "3", " 3 "):
        curve = ForceCurve(_columns([0, 0]), {"index": value})
        assert curve.metadata["index"] == 3 and type(curve.metadata["index"]) is int
