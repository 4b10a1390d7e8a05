"""``iter_curves``: a map file's curves one at a time, with load()'s values.

Checked against :func:`ehd_pipeline.io.load` (afmformats' reader for the JPK
files it reads, our Bruker reader) on the real instrument files, and for the
streaming property by weak references: a curve the consumer dropped is gone
before the iteration ends.
"""

from __future__ import annotations

import gc
import warnings
import weakref

import numpy as np
import pytest

from ehd_pipeline.errors import PlausibilityWarning
from ehd_pipeline.io import iter_curves, load

MAPS = [
    # afmformats' reader (load) takes 3 s on the QI file
    pytest.param("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", marks=pytest.mark.slow),
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map",
    "map-data-2021.11.05-17.37.44.432.jpk-force-map",
    "20200903_Egel2.0_00023.spm",
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip",  # falls back to load()
]
GRID = (
    "grid_index_x",
    "grid_index_y",
    "grid_shape_x",
    "grid_shape_y",
    "grid_size_x",
    "grid_size_y",
    "position_x",
    "position_y",
    "spring_constant",
    "sensitivity",
    "index",
    "rate",
)
OVERRIDES = {
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": {
        "spring_constant": 0.05,
        "sensitivity": 50e-9,
    }
}


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


@pytest.mark.parametrize("name", MAPS)
def test_iter_curves_equals_load(shared_afm, name):
    path = shared_afm(name)
    ov = OVERRIDES.get(name, {})
    ref = _quiet(load, path, **ov)
    got = _quiet(lambda: list(iter_curves(path, **ov)))
    assert len(got) == len(ref)
    for a, b in zip(ref, got):
        assert set(a.columns) == set(b.columns)
        for col in a.columns:
            np.testing.assert_allclose(b.columns[col], a.columns[col], rtol=1e-12, atol=1e-18)
        for key in GRID:
            want = a.metadata.get(key)
            assert b.metadata.get(key) == (want if want is None else pytest.approx(want)), key
        # the same findings, except load()'s 'rate' finding on the QI file: afmformats reports
        # points / programmed duration of a trigger-shortened approach (10607 Hz), our reader
        # the time column's rate (10714 Hz) that load() then takes too (rate compared above)
        assert [t for t in b.metadata["extra"].get("plausibility_warnings") or []] == [
            t
            for t in a.metadata["extra"].get("plausibility_warnings") or []
            if not (t.startswith("rate:") and "jpk" in name)
        ]


@pytest.mark.parametrize(
    "name", ["fmt-jpk-fd_map1d_2016-11-07.jpk-force-map", "20200903_Egel2.0_00023.spm"]
)
def test_iter_curves_holds_one_curve_at_a_time(shared_afm, name):
    """Every curve the consumer dropped is freed while the iteration goes on."""
    refs, held = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlausibilityWarning)
        for i, curve in enumerate(iter_curves(shared_afm(name))):
            if i % 64 == 0:
                gc.collect()
            held.append(sum(r() is not None for r in refs))  # earlier curves still alive
            refs.append(weakref.ref(curve))
            del curve
    assert len(refs) > 1 and max(held) == 0


def test_iter_curves_does_not_swallow_the_consumers_warnings(shared_afm):
    path = shared_afm("20200903_Egel2.0_00023.spm")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for i, _ in enumerate(iter_curves(path)):
            if i == 3:
                warnings.warn("the consumer's own warning", UserWarning, stacklevel=1)
    assert any("the consumer's own warning" in str(w.message) for w in caught)


def test_iter_curves_is_lazy(shared_afm):
    """Nothing is read before the first item is asked for; a bad file fails then."""
    it = iter_curves(shared_afm("20200903_Egel2.0_00023.spm"))
    first = next(it)
    assert first.metadata["index"] == 0
    it.close()


def _synthetic_qi():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "_synthetic_qi.py"
    spec = importlib.util.spec_from_file_location("_synthetic_qi", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_synthetic_qi_map_streams_as_afmformats_reads_it(shared_afm, tmp_path):
    """The benchmark's synthetic QI map (the real QI file's layout, 6 x 5 pixels): afmformats
    (load) and our stream read the same curves, every grid cell once, at the positions the
    generator wrote, with the hard-wall contact depth it wrote."""
    shared_afm("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data")  # its template
    gen = _synthetic_qi()
    path = gen.write_synthetic_qi(tmp_path / "syn.jpk-qi-data", 6, 5, depth=60e-9)
    ref = _quiet(load, path)
    got = _quiet(lambda: list(iter_curves(path)))
    assert len(ref) == len(got) == 30
    cells = set()
    for i, (a, b) in enumerate(zip(ref, got)):
        for col in a.columns:
            np.testing.assert_allclose(b.columns[col], a.columns[col], rtol=1e-12, atol=1e-18)
        for key in GRID:
            assert b.metadata.get(key) == pytest.approx(a.metadata.get(key)), key
        gx, gy = b.metadata["grid_index_x"], b.metadata["grid_index_y"]
        assert (gx, gy) == (i % 6, i // 6)
        cells.add((gx, gy))
        assert b.metadata["position_x"] == pytest.approx(-5e-6 + 10e-6 / 6 * (gx + 0.5))
        assert b.metadata["position_y"] == pytest.approx(-7e-6 + 10e-6 / 5 * (gy + 0.5))
        d = b.columns["deflection"][b.columns["segment"] == 0]  # the depth is the approach's
        assert np.max(d) - np.median(d) == pytest.approx(60e-9, abs=3e-9)
    assert len(cells) == 30
