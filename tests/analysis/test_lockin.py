"""Lock-in and G', G'' from time series: known sinusoids, noise coverage, and the
nonlinear time-domain solver against the linear frequency-domain response."""

import math

import numpy as np
import pytest

from ehd_pipeline.analysis.lockin import dynamic_response_from_series, lock_in
from ehd_pipeline.errors import EhdError


def test_lock_in_recovers_a_known_harmonic_on_a_drift():
    f = 37.0
    t = np.linspace(0, 5 / f, 5 * 64, endpoint=False)
    y = 3.0 + 0.2 * t + 1.5 * np.cos(2 * math.pi * f * t + 0.7)
    r = lock_in(t, y, f)
    assert r.amplitude == pytest.approx(1.5, rel=1e-10)
    assert r.phase == pytest.approx(0.7, abs=1e-10)
    assert r.offset == pytest.approx(3.0 + 0.2 * t.mean(), rel=1e-10)
    assert r.drift == pytest.approx(0.2, rel=1e-8)


def test_lock_in_errors_cover_white_noise():
    rng = np.random.default_rng(1)
    f, sigma = 10.0, 0.3
    t = np.sort(rng.uniform(0, 3 / f, 600))  # non-uniform sampling
    X = 0.8 - 0.4j
    z = []
    for _ in range(400):
        y = (X * np.exp(2j * math.pi * f * t)).real + sigma * rng.standard_normal(t.size)
        r = lock_in(t, y, f)
        z.append([(r.X.real - X.real) / r.X_err, (r.X.imag - X.imag) / r.X_err])
    z = np.abs(np.asarray(z))
    assert 0.60 < np.mean(z < 1) < 0.76  # 68 % expected
    assert np.mean(z < 2) > 0.93


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"frequency": 0.0}, "frequency"),
        ({"frequency": 0.1}, "periods"),
        ({"frequency": 400.0}, "samples per period"),
    ],
)
def test_lock_in_refuses_what_it_cannot_resolve(kw, msg):
    t = np.linspace(0, 1, 500)
    with pytest.raises(EhdError, match=msg):
        lock_in(t, np.sin(t), **kw)


def test_series_to_response_with_a_known_complex_stiffness():
    """D(t) = D0 - v t + A sin(wt), F = F_s(D) - Re(G delta e^{iwt}): the windows give G
    and the window-centre distance."""
    f, A, v = 50.0, 1e-9, 2e-8
    G_true = 3.0 + 40.0j
    t = np.arange(0, 40 / f + 1e-3 / f, 1 / (f * 100))  # 40 whole periods, end included
    Dm = 500e-9 - v * t
    D = Dm + A * np.sin(2 * math.pi * f * t)
    delta = -1j * A  # A sin = Re(-iA e^{iwt})
    F = 1e-9 + (-(G_true * delta) * np.exp(2j * math.pi * f * t)).real
    resp = dynamic_response_from_series(
        t, D, F, f, periods=4, metadata={"radius_of_curvature": 2e-2}
    )
    assert resp.distance.size == 10
    np.testing.assert_allclose(resp.storage, G_true.real, rtol=1e-6)
    np.testing.assert_allclose(resp.loss, G_true.imag, rtol=1e-7)
    centres = 500e-9 - v * (np.arange(10) + 0.5) * 4 / f
    # the offset is D at the mean time of the samples (half a sample off the centre)
    np.testing.assert_allclose(np.sort(resp.distance), np.sort(centres), rtol=1e-5)
    assert resp.amplitude == pytest.approx(A, rel=1e-6)


@pytest.mark.slow
def test_solver_time_series_give_the_linear_response():
    """A slow approach with a superposed oscillation, integrated by the nonlinear solver,
    locked-in window by window, against the frequency-domain linearisation (independent
    route) at the windows' distances."""
    from ehd_pipeline.solver import Scene, solve
    from ehd_pipeline.solver.oscillation import crossover_distance, frequency_response

    R, mu, f, E = 5e-3, 1e-3, 100.0, 1e6
    Dc = crossover_distance(R, mu, f, E, 0.5)
    A = 2e-3 * Dc
    v = 0.02 * A * 2 * math.pi * f  # slow mean approach
    periods = 6
    d = {
        "probe": {"radius": R},
        "fluid": {"viscosity": mu},
        "wall": {"model": "half_space", "youngs_modulus": E, "poisson_ratio": 0.5},
        "drive": {
            "start_separation": 1.5 * Dc,
            "velocity": v,
            "oscillation": {"amplitude": A, "frequency": f},
            "stop": {"time": periods / f},
        },
        "numerics": {"rtol": 1e-6, "save_profiles": False, "grid_points": 60},
    }
    res = solve(Scene.from_dict(d))
    assert res.status == "stop_condition", res.message
    # the first window holds the start-up transient
    resp = dynamic_response_from_series(res.t, res.D, res.F, f, periods=2)
    ref = frequency_response(Scene.from_dict(d), resp.distance)
    np.testing.assert_allclose(resp.loss[:-1], ref.loss[:-1], rtol=2e-3)
    np.testing.assert_allclose(resp.storage[:-1], ref.storage[:-1], rtol=5e-3)
