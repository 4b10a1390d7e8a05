"""Fits checked against data whose physics this project did not compute (tests/analysis/_truth.py).

The curves come from a numerical Poisson-Boltzmann solution (double layer), a numerical
integration of the slip Reynolds equation (drainage), van der Waals, cantilever drag and a
cantilever ODE, with white noise, a baseline offset and tilt and an unknown height offset,
written as afmformats ``.tab`` files by afmformats; they are loaded, preprocessed and fitted
the way a user would.
"""

from __future__ import annotations

import warnings

import _ehd_tests_truth as T  # registered by tests/analysis/conftest.py
import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.analysis import decouple as dc
from ehd_pipeline.analysis import stages as st

#: The coverage set: 10 mM (Debye length 3.0 nm), psi = -40 mV on both surfaces, slip 5 nm
#: on both walls, A = 8e-21 J, drag 1.5e-6 N s/m, k = 0.12 N/m, 15 pN noise.
TRUTH = T.Truth(points_per_segment=250)
SPEEDS = (2e-6, 8e-6, 20e-6, 60e-6)
#: Fitted separations: from 5 Debye lengths (the weak-overlap form the model uses holds there
#: to 0.7 % for the PB truth: checked in test_truth_generators.py) to 500 nm.
FIT_RANGE = (15e-9, 500e-9)
PIPELINE = [
    "force",
    "split",
    {"stage": "baseline", "options": {"tilt": "common"}},
    "velocity",
    {"stage": "contact", "options": {"method": "consensus"}},
    "separation",
]
#: the Debye length from the known salt (10 mM): with it free, lambda and the potential product
#: are nearly degenerate over separations >= 5 lambda (a singular covariance in ~1 of 20 draws)
DLVO = {"dlvo": {"model": "linear_superposition", "charge": "product", "debye": "ionic_strength"}}


def _truth_values(truth: T.Truth, n_curves: int) -> dict:
    values = {
        "slip_length": truth.slip_length,
        "hamaker_constant": truth.hamaker_constant,
        "surface_potential_product": truth.surface_potential_product,
    }
    values.update({f"drag_coefficient__{i}": truth.drag_coefficient for i in range(n_curves)})
    return values


def _prepared(tmp_path, truth, speeds, seed):
    preps = []
    for j, v in enumerate(speeds):
        path = T.write_tab(
            T.clean_curve(truth, v), tmp_path / f"s{seed}_v{j}.tab", seed=1000 * seed + j
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            preps.append(st.run_pipeline(ehd.load(path)[0], PIPELINE))
    return preps


def _fit(preps, truth, start=None):
    fixed = {
        "radius": truth.radius,
        "viscosity": truth.viscosity,
        "temperature": truth.temperature,
        "relative_permittivity": truth.relative_permittivity,
        "ionic_strength": truth.concentration,
        # the hard-wall contact gives the zero; a free zero offset and the double layer
        # are degenerate (P exp(-(D - z0)/lambda))
        "zero_offset": 0.0,
    }
    return dc.fit_global(
        preps, options=DLVO, fixed=fixed, fit_range=FIT_RANGE, check=False, values=start
    )


@pytest.mark.slow
def test_stated_uncertainties_cover_the_truth(tmp_path):
    """>= 20 noise draws: 55-80 % of the true values within 1 sigma, >= 90 % within 2."""
    truth = _truth_values(TRUTH, len(SPEEDS))
    start = {k: v for k, v in truth.items() if "__" not in k}
    start["drag_coefficient"] = TRUTH.drag_coefficient
    z, on_bound = [], []
    for seed in range(20):
        preps = _prepared(tmp_path, TRUTH, SPEEDS, seed)
        # the hard-wall contact is found to a fraction of a nanometre
        for p in preps:
            assert abs(p.contact.position - TRUTH.height_offset) < max(
                3 * p.contact.uncertainty, 0.5e-9
            )
        # started at the truth: this test is about the stated errors, not the search
        res = _fit(preps, TRUTH, start)
        assert res.success, (seed, res.status, res.message)
        for name, value in truth.items():
            p = res.params[name]
            if p.at_bound == "physical_minimum":
                # held on its physical limit (e.g. the drag of the slowest curve, 3 pN
                # against 15 pN noise, at 0): no standard error to test, but counted
                on_bound.append((seed, name, p.value))
                continue
            assert p.stderr is not None and p.stderr > 0, (seed, name)
            z.append((name, (p.value - value) / p.stderr))
    assert len(on_bound) <= 0.05 * (len(z) + len(on_bound)), on_bound
    zs = np.array([abs(v) for _, v in z])
    within1, within2 = np.mean(zs < 1.0), np.mean(zs < 2.0)
    worst = sorted(z, key=lambda t: -abs(t[1]))[:5]
    print(
        f"coverage: {within1:.1%} within 1 sigma, {within2:.1%} within 2 sigma of {zs.size} "
        f"values; {len(on_bound)} on a physical bound; worst {worst}"
    )
    assert 0.55 <= within1 <= 0.80, (within1, within2, worst)
    assert within2 >= 0.90, (within1, within2, worst)
