"""Map runs: every curve fitted on its own into parameter maps; a bad curve is a status.

The grid is made of the rigid example's curves (drainage + drag + DLVO, the truth in its
truth.json) placed on a 2 x 2 grid, one of them cut to 40 points (cannot be preprocessed).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.workflow import load_experiment
from ehd_pipeline.workflow._map import STATUS_CODES, analyse_map, is_map

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
TRUTH = json.loads((RIGID / "truth.json").read_text())


def _grid_curves():
    (c,) = ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    (fast,) = ehd.load(RIGID / "silica_v02000nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    grid = dict(grid_shape_x=2, grid_shape_y=2, grid_size_x=2e-6, grid_size_y=2e-6)
    cut = c.replace_columns(**{k: v[:40] for k, v in c.columns.items()})
    curves = []
    for i, (base, gx, gy) in enumerate([(c, 0, 0), (fast, 1, 0), (c, 0, 1), (cut, 1, 1)]):
        curves.append(base.with_metadata(index=i, grid_index_x=gx, grid_index_y=gy, **grid))
    return curves


def test_map_detection():
    curves = _grid_curves()
    assert is_map(curves, {}) and is_map(curves, {"map": "auto"})
    assert not is_map(curves, {"map": False}) and not is_map(curves[:1], {})
    plain = [
        c.with_metadata() for c in ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12)
    ]
    assert not is_map(plain * 2, {}) and is_map(plain, {"map": True})


@pytest.mark.slow
def test_map_fit_gives_parameter_maps_and_statuses(tmp_path):
    exp = load_experiment(RIGID)
    run = exp.run("slowest")
    lines = []
    (rec,) = analyse_map(exp, run, _grid_curves(), ["drainage+drag+dlvo"], lines.append)
    assert rec.name == "map-drainage+drag+dlvo"
    status = rec.arrays["status"].values
    assert status.shape == (2, 2)
    names = [STATUS_CODES[int(s)] for s in status.ravel()]
    assert names[3] in ("preprocessing_failed", "failed")  # the cut curve
    assert all(n in ("ok", "at_physical_bound") for n in names[:3]), rec.message
    A = rec.arrays["hamaker_constant"].values
    dA = rec.arrays["hamaker_constant_stderr"].values
    assert rec.arrays["hamaker_constant"].unit == "J"
    assert np.isnan(A[1, 1]) and np.all(np.isfinite(A.ravel()[:3]))
    z = np.abs(A.ravel()[:3] - TRUTH["hamaker_constant"]) / dA.ravel()[:3]
    assert np.all(z < 3), z
    assert np.all(np.isfinite(rec.arrays["contact"].values.ravel()[:3]))
    np.testing.assert_allclose(rec.arrays["x"].values, [[0.5e-6, 1.5e-6]] * 2)
    assert rec.statistics["grid_size_x"] == 2e-6 and rec.statistics["n_curves"] == 4
    assert any(line.startswith("map 4/4") for line in lines)
    # the report page
    from ehd_pipeline.io.results import read_results, write_results
    from ehd_pipeline.report.pdf import build_report

    out = tmp_path / "map.h5"
    write_results(
        out,
        measurements=_grid_curves(),
        analyses=[rec],
        configuration={"experiment": "map", "run": "test"},
    )
    outcome = build_report(read_results(out), tmp_path / "map.pdf")
    assert "map:map-drainage+drag+dlvo" in outcome.sections


def _with(run, **analysis):
    import dataclasses
    from types import MappingProxyType

    return dataclasses.replace(run, analysis=MappingProxyType({**run.analysis, **analysis}))


@pytest.mark.slow
def test_map_consumes_curves_as_a_stream():
    """A map given as a generator: the parent holds a bounded number of curves at once
    (counted by weak references to every curve the generator made), not the map."""
    import gc
    import weakref

    exp = load_experiment(RIGID)
    # every curve ends at once (too few points for the fit): the test is of the streaming
    run = _with(exp.run("slowest"), map_processes=2, map_chunk=2, map_min_points=10**9)
    (c,) = ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    grid = dict(grid_shape_x=6, grid_shape_y=4, grid_size_x=6e-6, grid_size_y=4e-6)
    refs, alive = [], []

    def curves():
        for i in range(24):
            gc.collect()
            alive.append(sum(r() is not None for r in refs))
            curve = c.with_metadata(index=i, grid_index_x=i % 6, grid_index_y=i // 6, **grid)
            refs.append(weakref.ref(curve))
            yield curve

    (rec,) = analyse_map(exp, run, curves(), ["drainage+drag+dlvo"], lambda line: None)
    bound = 2 * 2 * 2 + 2 + 1  # 2 chunks per worker in flight, the chunk being built, one
    assert len(refs) == 24 and max(alive) <= bound < 24
    assert rec.statistics["max_curves_held"] <= bound
    status = rec.arrays["status"].values
    assert status.shape == (4, 6)
    assert {STATUS_CODES[int(s)] for s in status.ravel()} == {"too_few_points"}
    assert rec.statistics["count_too_few_points"] == 24
    np.testing.assert_array_equal(rec.arrays["index"].values.ravel(), np.arange(24))


def test_map_screen_names_a_curve_without_signal():
    """Beyond 600 nm the slowest curve holds no force the model could fit: the closed-form
    Reynolds drainage 6 pi mu R^2 v / D there is below the noise (summed signal < 3 sigma),
    and the double layer (Debye length 9.6 nm) and van der Waals forces are nil; the screen
    says 'no_signal' at once. Over the run's own fit range it lets the fit go on."""
    from ehd_pipeline.workflow import _afm
    from ehd_pipeline.workflow._map import screen

    exp = load_experiment(RIGID)
    (c,) = ehd.load(RIGID / "silica_v00500nm_s.txt", spring_constant=0.12, probe_radius=5e-6)
    model = "drainage+drag+dlvo"
    run = exp.run("slowest")
    _, (prep,) = _afm._preprocess(exp, run, [c], lambda line: None)
    assert screen(exp, run, model, prep) is None
    far = _with(run, fit_range={"min": 6e-7})
    _, (prep,) = _afm._preprocess(exp, far, [c], lambda line: None)
    m = prep.approach & (prep.separation > 6e-7)
    drainage = 6 * np.pi * 0.00089 * (5e-6) ** 2 * np.abs(prep.velocity[m]) / prep.separation[m]
    assert np.sqrt(np.sum((drainage / prep.baseline.scatter("approach")) ** 2)) < 3
    rec = screen(exp, far, model, prep)
    assert rec is not None and rec.status == "no_signal", rec
    assert "not identifiable" in rec.message


@pytest.mark.parametrize(
    "contact, why",
    [(None, "adheres"), ("constant_compliance", "indentation")],
)
def test_map_of_a_gel_force_volume_ends_fast_as_compliant(shared_afm, tmp_path, contact, why):
    """The Bruker force volume indents a hydrogel: the constant-compliance contact slope is
    ~0.1 k. With that contact the rigid-wall model would be fitted to indentation; with the
    default (consensus: the onset on a compliant sample) to the retract, where the gel
    follows the adhering probe. Each curve ends as 'compliant_sample' (read as a stream)."""
    import itertools

    import yaml

    from ehd_pipeline.io import iter_curves

    fv = shared_afm("20200903_Egel2.0_00023.spm")
    folder = tmp_path / "fv"
    folder.mkdir()
    (folder / fv.name).symlink_to(fv)
    doc = {
        "instrument": "afm",
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 8.9e-4, "temperature": 298.15},
        "wall": {"model": "rigid"},
        "analysis": {
            "map_processes": 1,
            "map_chunk": 4,
            "map_min_points": 40,
            "models": ["drainage+drag+dlvo"],  # named: the screen's verdict, not hertz
            **({"contact_methods": [contact]} if contact else {}),
        },
        "runs": {"map": {"files": [fv.name]}},
    }
    (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
    exp = load_experiment(folder)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the contact and plausibility warnings of a gel
        (rec,) = analyse_map(
            exp,
            exp.run("map"),
            itertools.islice(iter_curves(fv), 6),
            ["drainage+drag+dlvo"],
            lambda line: None,
            n_curves=6,
        )
    assert rec.statistics["count_compliant_sample"] == 6, rec.message
    assert why in rec.message and "--model hertz" in rec.message
    assert np.isfinite(rec.arrays["contact"].values).sum() == 6


@pytest.mark.parametrize(
    "source",
    ["20200904_Egel4-Z1.0_00025.spm", "raw_examples/afm_soft_pdms/pdms_v02000nm_s.tsv"],
)
def test_the_compliant_verdict_rests_on_the_consensus_details(request, source):
    """The map screen's 'compliant_sample' verdict on a consensus contact reads two of its
    details (analysis.contact: the definitions excluded, the one chosen) through named
    attributes: on a real hydrogel curve (Bruker, ~0.1 k contact slope) and on the soft
    PDMS example the retract is called compliant; with either detail missing it is not, so
    a key renamed at one end (the verdict silently off) fails here."""
    import dataclasses

    from ehd_pipeline.analysis import contact as ct
    from ehd_pipeline.analysis import stages as st
    from ehd_pipeline.workflow._map import _compliant

    if source.startswith("raw_examples"):
        path = REPO / source
    else:
        path = request.getfixturevalue("shared_afm")(source)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the contact warnings of a compliant sample
        prep = st.run_pipeline(ehd.load(path)[0], ["force", "split", "baseline"])
        est = ct.find_contact(st.contact_input(prep), "consensus")
    assert est.chosen == "onset_fit" == est.details[ct.DETAIL_CHOSEN]
    assert "constant_compliance" in est.excluded
    assert dict(est.excluded) == est.details[ct.DETAIL_EXCLUDED]
    why = _compliant(est, ("approach", "retract"))
    assert "compliant" in why and est.excluded["constant_compliance"] in why
    assert _compliant(est, ("approach",)) == ""  # the approach onset is out of contact
    for key in (ct.DETAIL_EXCLUDED, ct.DETAIL_CHOSEN):
        details = {k: v for k, v in est.details.items() if k != key}
        assert _compliant(dataclasses.replace(est, details=details), ("retract",)) == ""


def _map_experiment(tmp_path, source, **analysis):
    import yaml

    folder = tmp_path / "exp"
    folder.mkdir()
    (folder / source.name).symlink_to(source)
    doc = {
        "instrument": "afm",
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 8.9e-4, "temperature": 298.15},
        "wall": {"model": "rigid"},
        "analysis": {"map_processes": 1, "map_chunk": 2, **analysis},
        "runs": {"map": {"files": [source.name]}},
    }
    (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
    return load_experiment(folder)


def test_a_map_run_is_streamed_from_file_to_results(shared_afm, tmp_path, monkeypatch):
    """run_analysis reads a map twice with iter_curves (fits, then the raw curves into the
    results file) and never through load_run, which lists every curve."""
    from ehd_pipeline.io.results import read_results
    from ehd_pipeline.workflow import run as wr

    src = shared_afm("fmt-jpk-fd_map2x2_extracted.jpk-force-map")
    exp = _map_experiment(tmp_path, src)

    def listed(*a, **k):
        raise AssertionError("a map run was loaded whole")

    monkeypatch.setattr(wr, "load_run", listed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = wr.run_analysis(exp, "map", tmp_path / "map.h5")
    assert out.n_measurements == 4
    res = read_results(out.path)
    assert len(res.measurements) == 4
    sha = ehd.data.file_sha256(src)
    assert [m.metadata["sha256"] for m in res.measurements] == [sha] * 4
    assert [m.metadata["index"] for m in res.measurements] == [0, 1, 2, 3]
    (name,) = [n for n in res.analyses if n.startswith("map-")]
    # (4 curves extracted from a 10 x 10 map: placed on its grid)
    assert np.count_nonzero(res.analyses[name].arrays["index"].values >= 0) == 4
    assert res.configuration["inputs"][0]["n_measurements"] == 4


def test_a_map_file_changed_between_the_passes_writes_nothing(shared_afm, tmp_path, monkeypatch):
    from ehd_pipeline.errors import FormatError
    from ehd_pipeline.workflow import run as wr

    exp = _map_experiment(tmp_path, shared_afm("fmt-jpk-fd_map2x2_extracted.jpk-force-map"))
    calls = []

    def sha(path):
        calls.append(path)
        return f"sha-{len(calls)}"

    monkeypatch.setattr(wr, "file_sha256", sha)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(FormatError, match="changed while the run was analysed"):
            wr.run_analysis(exp, "map", tmp_path / "map.h5")
    assert not (tmp_path / "map.h5").exists()
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]
