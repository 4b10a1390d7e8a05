"""raw_examples/generate.py: the same seed gives the same bytes; the committed files are current."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
RAW = REPO / "raw_examples"


@pytest.fixture(scope="module")
def generate():
    spec = importlib.util.spec_from_file_location("raw_examples_generate", RAW / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _tree(folder: Path) -> dict:
    return {
        p.relative_to(folder).as_posix(): _sha(p) for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.mark.slow
def test_rigid_experiment_matches_the_committed_files(generate, tmp_path):
    # closed forms + scipy only: fixed by the seed. Text and metadata files are
    # byte-identical; the numbers agree to 1e-4 relative (a newer numpy or scipy moves
    # the last printed digits of some values: root finding to a tolerance, summation order).
    generate.main(["--out", str(tmp_path), "--only", "afm_rigid_electrolyte"])
    folder = tmp_path / "afm_rigid_electrolyte"
    new, old = _tree(folder), _tree(RAW / "afm_rigid_electrolyte")
    assert set(new) == set(old) and len(new) == 6
    for f in new:
        if f.endswith(".txt"):
            x, y = _numbers(folder / f), _numbers(RAW / "afm_rigid_electrolyte" / f)
            assert x.shape == y.shape, f
            np.testing.assert_allclose(
                x, y, rtol=1e-4, atol=1e-6, err_msg=f"{f} is stale: run raw_examples/generate.py"
            )
        else:
            assert new[f] == old[f], f"{f} differs from the committed file"


@pytest.mark.slow
def test_another_seed_gives_other_noise(generate, tmp_path):
    generate.main(["--out", str(tmp_path), "--only", "afm_rigid_electrolyte", "--seed", "7"])
    a = (tmp_path / "afm_rigid_electrolyte" / "silica_v00500nm_s.txt").read_bytes()
    b = (RAW / "afm_rigid_electrolyte" / "silica_v00500nm_s.txt").read_bytes()
    assert a != b


def _numbers(path: Path) -> np.ndarray:
    vals = []
    for line in path.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        for cell in line.replace("\t", ",").split(","):
            try:
                vals.append(float(cell))
            except ValueError:
                pass
    return np.array(vals)


@pytest.mark.slow
def test_solver_experiments_are_deterministic_and_current(generate, tmp_path):
    names = ["afm_soft_pdms", "sfa_soft_layer_oil"]
    args = sum((["--only", n] for n in names), [])
    generate.main(["--out", str(tmp_path / "a")] + args)
    generate.main(["--out", str(tmp_path / "b")] + args)
    for n in names:
        a, b = _tree(tmp_path / "a" / n), _tree(tmp_path / "b" / n)
        assert a == b, f"{n}: two generations with the same seed differ"
        committed = _tree(RAW / n)
        assert set(a) == set(committed)
        # the committed files come from the current solver: the same values within 0.2 %
        # (a refinement of the solver's numerics moves them by less; a change of the
        # physics or of the generator by more: then regenerate)
        for f in a:
            if f.endswith((".csv", ".tsv", ".txt")):
                x, y = _numbers(tmp_path / "a" / n / f), _numbers(RAW / n / f)
                assert x.shape == y.shape, f
                np.testing.assert_allclose(
                    x,
                    y,
                    rtol=2e-3,
                    atol=1e-6,
                    equal_nan=True,
                    err_msg=f"{n}/{f} is stale: run raw_examples/generate.py",
                )


def test_examples_stay_small():
    total = sum(p.stat().st_size for p in RAW.rglob("*") if p.is_file())
    assert total < 4e6


@pytest.mark.slow
def test_feco_experiment_is_current(generate, tmp_path):
    import tifffile

    generate.main(["--out", str(tmp_path), "--only", "sfa_feco_soft_oil"])
    new, old = tmp_path / "sfa_feco_soft_oil", RAW / "sfa_feco_soft_oil"
    assert sorted(p.name for p in new.iterdir()) == sorted(p.name for p in old.iterdir())
    for name in ("approach.tif", "hg_lamp.tif"):
        a = tifffile.imread(new / name).astype(np.int64)
        b = tifffile.imread(old / name).astype(np.int64)
        assert a.shape == b.shape, name
        # the same seed: the same noise; a newer numpy/scipy may move a count here and there
        assert np.abs(a - b).max() <= 3 and np.mean(a != b) < 0.01, f"{name} is stale"
    for name in ("approach.series.csv",):
        np.testing.assert_allclose(
            _numbers(new / name),
            _numbers(old / name),
            rtol=2e-3,
            atol=1e-6,
            err_msg=f"{name} is stale",
        )
    for name in ("approach.feco.yaml", "experiment.yaml", "truth.json"):
        x, y = (new / name).read_text(), (old / name).read_text()
        if x != y:  # frame times come from the solver: equal to 1e-4
            import yaml

            fx, fy = yaml.safe_load(x), yaml.safe_load(y)
            tx = fx.get("frame_times") or fx.get("analysis", {}).get("times")
            ty = fy.get("frame_times") or fy.get("analysis", {}).get("times")
            np.testing.assert_allclose(tx, ty, rtol=1e-4, err_msg=name)
