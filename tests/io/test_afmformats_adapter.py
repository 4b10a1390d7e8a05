"""The afmformats -> ForceCurve adaptation on synthetic afmformats datasets.

These cover what the shared files do not: creep-compliance segment codes,
per-segment sampling rates, lazy metadata, bad columns and unsupported
imaging modes.
"""

from __future__ import annotations

import numpy as np
import pytest
from afmformats.errors import MissingMetaDataError as AfmMissing
from afmformats.meta import LazyMetaValue

from ehd_pipeline import FormatError, MissingMetadataError
from ehd_pipeline.io import _afmformats

RECIPE = _afmformats.AfmRecipe(
    name="synthetic", label="synthetic test format", maker="nobody", suffix=".syn"
)


def _dataset(n=6, **meta):
    seg = np.array([0] * (n // 2) + [1] * (n - n // 2), dtype=np.uint8)
    data = {
        "force": np.linspace(0, 5e-9, n),
        "height (piezo)": np.linspace(2e-6, 1e-6, n),
        "segment": seg,
    }
    md = {
        "spring constant": 0.1,
        "sensitivity": 5e-8,
        "rate approach": 1000.0,
        "imaging mode": "force-distance",
        "enum": 3,
        "feedback mode": "contact",
        "path": "/elsewhere/x",
        "z range": LazyMetaValue(lambda: 1 / 0),
    }
    md.update(meta)
    return {"data": data, "metadata": md}


def _load(tmp_path, datasets, **overrides):
    path = tmp_path / "x.syn"
    path.write_bytes(b"synthetic")

    def loader(p, meta_override=None):
        if isinstance(datasets, BaseException):
            raise datasets
        return datasets

    return _afmformats.load(path, RECIPE, loader, overrides)


def test_mapping_tables_and_extra(tmp_path):
    (curve,) = _load(tmp_path, [_dataset()])
    m = curve.metadata
    assert m["spring_constant"] == 0.1 and m["sensitivity"] == 5e-8 and m["rate"] == 1000.0
    assert m["format"] == "synthetic" and m["index"] == 0
    assert m["path"].endswith("x.syn")  # ours, not afmformats' "path"
    # keys without a counterpart of ours are kept with afmformats' name
    assert m["extra"]["enum"] == 3 and m["extra"]["feedback mode"] == "contact"
    # the lazy "z range" is not evaluated (it would divide by zero); ours is from the data
    assert m["ramp_size"] == pytest.approx(1e-6)
    np.testing.assert_allclose(curve.deflection, np.linspace(0, 5e-9, 6) / 0.1)
    np.testing.assert_allclose(curve.time, np.arange(6) / 1000.0)
    assert "time_source" in m["extra"]
    for afm_key, ours in _afmformats.METADATA_MAP.items():
        assert ours in _afmformats.METADATA, (afm_key, ours)


def test_per_segment_rates_give_a_continuous_time_base(tmp_path):
    (curve,) = _load(tmp_path, [_dataset(**{"rate retract": 500.0})])
    np.testing.assert_allclose(np.diff(curve.time), [1e-3, 1e-3, 1e-3, 2e-3, 2e-3])


def test_creep_compliance_segments_are_approach_pause_retract(tmp_path):
    ds = _dataset(n=6, **{"imaging mode": "creep-compliance"})
    ds["data"]["segment"] = np.array([0, 0, 1, 1, 2, 2], dtype=np.uint8)
    (curve,) = _load(tmp_path, [ds])
    np.testing.assert_array_equal(curve.segment, [0, 0, 2, 2, 1, 1])


def test_unsupported_mode_and_bad_segments(tmp_path):
    with pytest.raises(FormatError, match="stress-relaxation"):
        _load(tmp_path, [_dataset(**{"imaging mode": "stress-relaxation"})])
    ds = _dataset()
    ds["data"]["segment"] = np.array([0, 0, 0, 1, 1, 7], dtype=np.uint8)
    with pytest.raises(FormatError, match="segment"):
        _load(tmp_path, [ds])
    ds["data"]["segment"] = np.array([0, 0, 0.5, 1, 1, 1])
    with pytest.raises(FormatError, match="segment"):
        _load(tmp_path, [ds])


@pytest.mark.parametrize("bad", ["nan", "length", "2d", "text", "no force", "k<=0"])
def test_bad_columns_are_format_errors(tmp_path, bad):
    ds = _dataset()
    d = ds["data"]
    if bad == "nan":
        d["force"][2] = np.nan
    elif bad == "length":
        d["height (piezo)"] = d["height (piezo)"][:-1]
    elif bad == "2d":
        d["force"] = np.zeros((3, 2))
    elif bad == "text":
        d["force"] = np.array(["a"] * 6)
    elif bad == "no force":
        del d["force"]
    else:
        ds["metadata"]["spring constant"] = 0.0
    with pytest.raises(FormatError):
        _load(tmp_path, [ds])


def test_afmformats_errors_become_ours(tmp_path):
    class Weird(BaseException):  # afmformats' errors derive from BaseException
        pass

    with pytest.raises(FormatError, match="Weird: broken"):
        _load(tmp_path, Weird("broken"))
    with pytest.raises(MissingMetadataError) as info:
        _load(tmp_path, AfmMissing(["spring constant", "sensitivity"], "missing"))
    assert info.value.keys == ("spring_constant", "sensitivity")
    with pytest.raises(KeyboardInterrupt):
        _load(tmp_path, KeyboardInterrupt())
    with pytest.raises(FormatError, match="no curve"):
        _load(tmp_path, [])


def test_force_without_spring_constant_is_stored_as_force(tmp_path):
    ds = _dataset()
    del ds["metadata"]["spring constant"]
    (curve,) = _load(tmp_path, [ds])
    assert "force" in curve.columns and curve.missing_metadata() == ("spring_constant",)
    with pytest.raises(MissingMetadataError):
        curve.deflection
    (withk,) = _load(tmp_path, [_dataset()], spring_constant=0.2)
    np.testing.assert_allclose(withk.force, 2 * np.linspace(0, 5e-9, 6))  # deflection x new k


def test_no_time_and_no_rate_asks_for_the_rate_on_access(tmp_path):
    ds = _dataset()
    del ds["metadata"]["rate approach"]
    (bare,) = _load(tmp_path, [ds])  # loads: time is optional in the data model
    assert "time" not in bare.columns
    with pytest.raises(MissingMetadataError) as info:
        bare.time
    assert info.value.keys == ("rate",)
    assert "rate=" in str(info.value) and "--spring-constant" not in str(info.value)
    (curve,) = _load(tmp_path, [ds], rate=250.0)
    np.testing.assert_allclose(curve.time, np.arange(6) / 250.0)


def test_a_sensitivity_that_cannot_apply_is_recorded_as_such(tmp_path):
    ds = _dataset()
    del ds["metadata"]["sensitivity"]
    (curve,) = _load(tmp_path, [ds], sensitivity=1e-7)
    np.testing.assert_allclose(curve.deflection, np.linspace(0, 5e-9, 6) / 0.1)  # unchanged
    assert curve.metadata["sensitivity"] == 1e-7
    assert "recorded only" in curve.metadata["extra"]["sensitivity_override"]
    ds = _dataset()
    del ds["metadata"]["spring constant"]
    (curve,) = _load(tmp_path, [ds], sensitivity=1e-7)
    assert "forces in N" in curve.metadata["extra"]["sensitivity_override"]
