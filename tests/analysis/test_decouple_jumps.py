"""fit_global leaves out the points whose velocity filter spans a contact point or a jump."""

from __future__ import annotations

import numpy as np

from ehd_pipeline.analysis.decouple import _near_contact

SIGMA = 0.1e-9  # m, white noise of the tip position


def _trace(step_at=None, step=10e-9, n=400, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    tip = 20e-9 + 0.5e-9 * t + 1e-13 * t**3  # smooth motion (cubic)
    if step_at is not None:
        tip = tip + np.where(t >= step_at, step, 0.0)  # a snap-out: 10 nm in one sample
    return tip + rng.normal(0.0, SIGMA, n)


def test_smooth_motion_keeps_every_point():
    tip = _trace()
    mask = np.ones(tip.size, bool)
    assert _near_contact(mask, tip, tip, 7, 3, SIGMA).all()


def test_a_jump_removes_the_points_whose_window_reaches_it():
    tip = _trace(step_at=200)
    mask = np.ones(tip.size, bool)
    keep = _near_contact(mask, tip, tip, 7, 3, SIGMA)
    assert not keep[193:207].any()  # within the filter window of the jump
    assert keep[:185].all() and keep[215:].all()  # far from it untouched
    assert np.count_nonzero(~keep) < 30


def test_contact_points_remove_their_neighbours_only_within_the_segment():
    sep = np.linspace(-5e-9, 50e-9, 300)  # the first points in contact
    mask = np.zeros(400, bool)
    mask[100:] = True
    full = np.concatenate([np.full(100, 99e-9), sep])
    tip = full.copy()
    keep = _near_contact(mask, full, tip, 7, 3, 0.0)  # sigma 0: no jump test
    first_out = 100 + np.flatnonzero(sep > 0)[0]
    assert not keep[:100].any()  # outside the segment stays out
    assert not keep[100 : first_out + 7].any() and keep[first_out + 7 :].all()


def test_adhesive_contact_on_the_retract_is_excluded_although_its_separation_is_positive():
    """Retract: the sphere stays in hard contact (separation 0.001-0.5 nm, the tip does not
    move with the base, force -7 nN of adhesion) until it snaps off; those points are in
    contact, the free points after the snap-off and close approach points are not."""
    from ehd_pipeline.analysis.decouple import hard_contact

    rng = np.random.default_rng(1)
    n_c, n_f = 60, 200
    height = np.concatenate([np.linspace(0.0, 60e-9, n_c), np.linspace(61e-9, 300e-9, n_f)])
    sep = np.concatenate(
        [
            rng.uniform(0.001e-9, 0.5e-9, n_c),  # in contact, > 0
            np.linspace(8e-9, 250e-9, n_f),
        ]
    )
    tip = sep.copy()
    force = np.concatenate([np.linspace(17e-9, -7e-9, n_c), 1e-12 * rng.normal(size=n_f)])
    mask = np.ones(sep.size, bool)
    c = hard_contact(mask, sep, height, tip, force, 10e-12)
    assert c[:n_c].all() and not c[n_c:].any()
    # an approach close to a rigid wall (1-3 nm, strong repulsion, the tip moving with the
    # base) is not contact
    h2 = np.linspace(300e-9, 1e-9, 200)
    sep2 = np.linspace(300e-9, 1e-9, 200)
    f2 = 1e-9 / (sep2 / 1e-9)
    assert not hard_contact(np.ones(200, bool), sep2, h2, sep2, f2, 10e-12).any()
