"""Fringe orders of every frame on its own, from the contact fit (time linking is a hint).

The tracer labels the fringes of a frame consecutively (along the slit they never
cross); between frames its labels are only linked by prediction, which cannot follow a
jump of a fringe spacing or more. What fixes the orders is physics: with the contact fit
(mica thickness ``T`` and each order's contact wavelength) every fringe gives its own
``D``, and only the right integer offset ``m`` of the frame's labels makes them agree:

* a shift by one order swaps the parity of every fringe, and odd and even orders respond
  differently to the gap (the medium's index enters only the odd ones);
* a shift by two keeps the parity but adds about ``lambda_k / mu`` to each fringe's
  ``D``, which differs between fringes by ``~ (fringe spacing) / mu`` (12 nm for mica
  in water at 570 nm).

For each frame, the statistic of an offset ``m`` is the median over (up to
``rows`` evenly spaced) slit rows of the fringes' reduced chi^2 about their weighted
mean ``D`` (errors: the peak-position error and the model error, see
:func:`model_error`), capped at :data:`CHI2_CAP`; a row whose mean ``D`` is below
``-NEGATIVE_LIMIT`` (impossible) counts as the cap. Offsets are searched from -2 to the
one that puts the frame at ``max_thickness``, so a jump of any size within that range is
found. The offset with the smallest statistic wins if the statistic is at most
:data:`ACCEPT` and the runner-up's is at least :data:`SEPARATION` times larger (and
larger by :data:`ACCEPT`); otherwise the frame is flagged (``orders: ...``) and left NaN,
never resolved with a guess. A frame whose rows show one fringe only cannot be checked:
it keeps the time link's labels unless that link was a jump (then it is flagged).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MODEL_ABS",
    "MODEL_REL",
    "NEGATIVE_LIMIT",
    "OrderAssignment",
    "assign_orders",
    "model_error",
]

#: [m] A thickness below -NEGATIVE_LIMIT is impossible (flagged, never resolved).
NEGATIVE_LIMIT = 3e-9
#: [m] and [-]: the model-error term of each fringe's D, sqrt(MODEL_ABS^2 + (MODEL_REL D)^2):
#: what optical constants known to the literature's ~0.3 % (mica, medium, silver phase)
#: and a calibration map leave after referencing to each order's contact wavelength;
#: calibrated on the tests' tmm-rendered scenes (tests/feco/test_issue_scenes.py) so that
#: about 99 % of points lie within 3 h_err.
MODEL_ABS = 0.05e-9
MODEL_REL = 3e-3
#: cap of one row's reduced chi^2 in the order statistic
CHI2_CAP = 1e4
#: largest accepted order statistic (a median reduced chi^2)
ACCEPT = 16.0
#: the runner-up's statistic must exceed the winner's by this factor (and by ACCEPT)
SEPARATION = 4.0


def model_error(D) -> np.ndarray:
    """Model-error term [m] of a thickness D [m] (see :data:`MODEL_REL`)."""
    D = np.asarray(D, dtype=float)
    return np.sqrt(MODEL_ABS**2 + (MODEL_REL * D) ** 2)


@dataclass(frozen=True)
class OrderAssignment:
    """The integer label -> order offset of each frame.

    Attributes
    ----------
    offsets : ndarray of int, shape (n_t,)
        Add to the reference frame's order of a label to get the frame's order
        (0 for the reference, for flagged frames and for frames left to the hint).
    statistic, runner_up : ndarray, shape (n_t,)
        The winning offset's statistic and the best other one's (NaN: not computed).
    flags : tuple of str
        ``""`` or why the frame's orders could not be assigned (``"orders: ..."``).
    """

    offsets: np.ndarray
    statistic: np.ndarray
    runner_up: np.ndarray
    flags: tuple


def _row_statistic(D, s):
    """Per-row reduced chi^2 of the fringes (last axis) about their weighted mean."""
    ok = np.isfinite(D) & np.isfinite(s) & (s > 0)
    w = np.where(ok, 1.0 / np.where(ok, s, 1.0) ** 2, 0.0)
    n = ok.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (w * np.where(ok, D, 0.0)).sum(-1) / w.sum(-1)
        chi2 = (w * np.where(ok, D - mean[..., None], 0.0) ** 2).sum(-1)
        red = np.where(n > 1, chi2 / np.maximum(n - 1, 1), np.nan)
        mean_err = 1.0 / np.sqrt(w.sum(-1))
    red = np.minimum(red, CHI2_CAP)
    neg = mean < -NEGATIVE_LIMIT - 3.0 * mean_err
    return np.where(neg & (n > 0), CHI2_CAP, red)


def assign_orders(
    lam,
    lam_err,
    orders,
    contact,
    interferometer,
    *,
    reference_frame,
    max_offset,
    skip=(),
    hints=(),
    rows=24,
) -> OrderAssignment:
    """Integer order offset of each frame from the agreement of its fringes (module doc).

    Parameters
    ----------
    lam, lam_err : ndarray, shape (n_t, n_slit, n_labels)
        Fringe wavelengths [m] and their errors [m] (NaN: not seen).
    orders : ndarray of int, shape (n_labels,)
        The reference frame's order of each label.
    contact : ContactFit
        Covering every order that an offset in the search range can reach.
    interferometer
        The thickness model (``thickness(wavelength, order, contact)``).
    reference_frame : int
        Its offset is 0 by definition.
    max_offset : int
        Largest offset searched (the caller's ``2 mu D_max / lambda_min + 1`` for the
        largest thickness ``D_max`` it allows); the smallest is -2.
    skip : sequence of bool
        Frames not to assign (already flagged).
    hints : sequence of str
        The tracer's per-frame link notes (non-empty: the time link was a jump).
    rows : int
        Largest number of slit rows used per frame.
    """
    n_t = lam.shape[0]
    cands = np.arange(-2, int(max_offset) + 1)
    offsets = np.zeros(n_t, dtype=int)
    stat = np.full(n_t, np.nan)
    second = np.full(n_t, np.nan)
    flags = [""] * n_t
    for f in range(n_t):
        if f == reference_frame or (len(skip) > f and skip[f]):
            continue
        jumped = len(hints) > f and bool(hints[f])
        fin = np.isfinite(lam[f])
        usable = np.nonzero(fin.sum(1) >= 2)[0]
        if usable.size == 0:
            if jumped:
                flags[f] = (
                    "orders: only one fringe per row, so its order cannot be checked, "
                    f"and the time link was a {hints[f]}"
                )
            continue
        pick = usable[
            np.unique(np.linspace(0, usable.size - 1, min(rows, usable.size)).round().astype(int))
        ]
        ls, es = lam[f, pick], lam_err[f, pick]  # (R, L)
        order_m = orders[None, None, :] + cands[:, None, None]  # (M, 1, L)
        lb = np.broadcast_to(ls[None], (cands.size,) + ls.shape)
        th = interferometer.thickness(lb, np.broadcast_to(order_m, lb.shape), contact)
        D = th.thickness
        s = np.hypot(np.abs(th.dthickness_dwavelength) * es[None], model_error(D))
        red = _row_statistic(D, s)  # (M, R)
        with np.errstate(invalid="ignore"):
            red = np.where(np.isfinite(red), red, CHI2_CAP)
        score = np.median(red, axis=1)
        o = np.argsort(score, kind="stable")
        best, runner = o[0], o[1]
        stat[f], second[f] = score[best], score[runner]
        if score[best] > ACCEPT:
            flags[f] = (
                f"orders: no integer order offset makes the fringes agree (best "
                f"statistic {score[best]:.3g} > {ACCEPT:g}: a wrong or merged fringe, "
                "or a gap outside -3 nm .. max_thickness)"
            )
        elif score[runner] < max(SEPARATION * score[best], score[best] + ACCEPT):
            flags[f] = (
                f"orders: ambiguous (offsets {int(cands[best])} and "
                f"{int(cands[runner])} fit with statistics {score[best]:.3g} and "
                f"{score[runner]:.3g})"
            )
        else:
            offsets[f] = int(cands[best])
    return OrderAssignment(offsets=offsets, statistic=stat, runner_up=second, flags=tuple(flags))
