"""Variable-order BDF: the step formulas, and the cost of an approach at a given accuracy.

The cost counters are asserted at an accuracy measured against a converged reference (the
same grid at rtol = 1e-7), with the error scaled by the requested tolerance (as
scipy.integrate's tests do), never against wall-clock time.
"""

from __future__ import annotations

import numpy as np
import pytest

from ehd_pipeline.solver import solve
from ehd_pipeline.solver.stepping import MAX_ORDER, bdf_coefficients, bdf_weights

from .test_error_estimate import case


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_bdf_weights_differentiate_polynomials_of_degree_k_exactly(k):
    """ydot_{n+1} = (alpha0 y_{n+1} - sum c_j y_{n+1-j}) / dt is the exact derivative of any
    polynomial of degree <= k (the definition of BDF-k), on uneven steps."""
    rng = np.random.default_rng(k)
    steps = rng.uniform(0.3, 1.7, k) * 0.1
    ts = [1.0]
    for s in steps:
        ts.append(ts[-1] - s)
    a0, c = bdf_weights(ts)
    dt = ts[0] - ts[1]
    for deg in range(k + 1):
        coef = rng.standard_normal(deg + 1)
        y = [np.polyval(coef, t) for t in ts]
        exact = np.polyval(np.polyder(coef), ts[0]) if deg else 0.0
        approx = (a0 * y[0] - sum(cj * yj for cj, yj in zip(c, y[1:]))) / dt
        assert approx == pytest.approx(exact, rel=1e-7, abs=1e-7 * max(abs(v) for v in y) / dt)
    # the degree k + 1 is not exact (the formula has order k, not more)
    coef = np.zeros(k + 2)
    coef[0] = 1.0
    y = [np.polyval(coef, t) for t in ts]
    approx = (a0 * y[0] - sum(cj * yj for cj, yj in zip(c, y[1:]))) / dt
    assert abs(approx - (k + 1) * ts[0] ** k) > 1e-6


def test_bdf_weights_reduce_to_the_bdf2_formula():
    a0, c = bdf_weights([1.0, 0.7, 0.55])
    ref = bdf_coefficients((0.3, 0.15), 2)
    assert (a0, *c) == pytest.approx(ref, rel=1e-14)
    a0, c = bdf_weights([1.0, 0.7])
    assert a0 == pytest.approx(1.0) and c == pytest.approx([1.0])


#: (case, rtol) -> upper bounds on (steps, rhs evaluations, Newton iterations), ~1.2 x the
#: counts measured with BDF orders 1-4 at N = 41; BDF2 alone (the solver before) took
#: 52 steps / 254 rhs evaluations at rtol 1e-3 and 104 / 518 at rtol 1e-4 with errors of
#: 2.5 and 4.9 x rtol (colloid probe), 56 / 293 and 109 / 542 (SFA).
COST = {
    ("colloid probe", 1e-3): (65, 265, 195),
    ("colloid probe", 1e-4): (82, 370, 285),
    ("SFA", 1e-3): (75, 285, 205),
    ("SFA", 1e-4): (88, 390, 300),
}


@pytest.mark.parametrize("name", ["colloid probe", "SFA"])
def test_cost_at_the_requested_accuracy(name):
    """Force and w0 at the stop within 2 x rtol of the converged value (measured: colloid
    0.09 / 0.83 x rtol for F, 0.13 / 1.2 x for w0 at rtol 1e-3 / 1e-4; SFA <= 0.4 x), at
    fewer steps, residual evaluations and Newton iterations than the bounds (and than BDF2
    needed for errors 3-5x larger); the order rises to the maximum."""
    tight = solve(case(name, 41, 1e-7), error_estimate=False)
    assert tight.success
    for rtol in (1e-3, 1e-4):
        res = solve(case(name, 41, rtol), error_estimate=False)
        assert res.success, res.message
        eF = abs(res.F[-1] / tight.F[-1] - 1) / rtol
        ew = abs(res.w0[-1] / tight.w0[-1] - 1) / rtol
        assert eF <= 2.0 and ew <= 2.0, (rtol, eF, ew)
        c = res.counters
        steps, rhs, newton = COST[(name, rtol)]
        assert c.steps <= steps and c.rhs_evaluations <= rhs and c.newton_iterations <= newton, c
        assert int(res.step_orders.max()) == MAX_ORDER
        assert res.step_orders[1] == 1  # the start: BDF1
