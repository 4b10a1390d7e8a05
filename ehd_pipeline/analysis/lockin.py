r"""Lock-in: amplitude and phase of a known frequency in a sampled time series.

:func:`lock_in` fits, by linear least squares over the given samples (uniform
or not),

.. math:: y(t) = a_0 + a_1 (t - \bar t) + \mathrm{Re}\big(X e^{i\omega t}\big) + \epsilon,

i.e. an offset, a linear drift (the slow approach under the oscillation) and
one harmonic with complex amplitude ``X = c - i s`` (``c cos + s sin``). The
window should hold whole periods (the drift term then decouples from the
harmonic). Errors: the covariance of the least-squares estimate with the
residual variance, valid for white noise; correlated noise or a drift that
is not linear within the window make them optimistic (check
``reduced_chi2``-like ``residual_rms`` against the instrument noise).

:func:`dynamic_response_from_series` turns a recorded separation D(t) and
force F(t) with a superposed oscillation into a
:class:`~ehd_pipeline.data.DynamicResponse`: windows of ``periods`` whole
periods, each locked-in on both signals, ``G = -F_hat/delta_hat`` and the
window's mean separation (the fitted offset of D at the mean time of the
window's samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..data import DynamicResponse
from ..errors import FitError

__all__ = ["LockInResult", "lock_in", "dynamic_response_from_series"]


@dataclass(frozen=True, kw_only=True)
class LockInResult:
    """One lock-in estimate (units of the signal; phase in radians).

    Attributes
    ----------
    X : complex
        Complex amplitude, ``y ~ Re(X e^{i omega t})``.
    amplitude, phase : float
        ``|X|`` and ``arg X`` [rad].
    X_err : float
        One-sigma error of the real and of the imaginary part of X (equal for
        whole periods and white noise).
    offset, drift : float
        Mean at the window centre and slope [unit/s].
    residual_rms : float
        RMS of the residual.
    n : int
        Samples used.
    """

    X: complex
    X_err: float
    offset: float
    drift: float
    residual_rms: float
    n: int

    @property
    def amplitude(self) -> float:
        return abs(self.X)

    @property
    def phase(self) -> float:
        return math.atan2(self.X.imag, self.X.real)


def lock_in(time, signal, frequency) -> LockInResult:
    """Amplitude and phase of ``frequency`` [Hz] in ``signal(time)`` (see the module docstring).

    Raises
    ------
    FitError
        Fewer than 5 samples, non-finite values, less than one period covered,
        or fewer than 4 samples per period.
    """
    t = np.asarray(time, dtype=float)
    y = np.asarray(signal, dtype=float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 5:
        raise FitError(
            f"lock-in needs 1-D time and signal of equal length >= 5, got {t.shape} and {y.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise FitError("lock-in: time or signal has non-finite values")
    f = float(frequency)
    if not math.isfinite(f) or f <= 0:
        raise FitError(f"lock-in frequency must be > 0 Hz, got {frequency!r}")
    span = t.max() - t.min()
    if span * f < 0.999:
        raise FitError(f"lock-in window covers {span * f:.3g} periods; at least one is needed")
    if t.size < 4 * span * f:
        raise FitError(
            f"lock-in: {t.size / (span * f):.3g} samples per period; at least 4 "
            "are needed (sampling below Nyquist)"
        )
    w = 2.0 * math.pi * f
    tc = t - t.mean()
    A = np.column_stack([np.ones_like(t), tc, np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = max(t.size - 4, 1)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    c, s = coef[2], coef[3]
    X_err = math.sqrt(max(0.5 * (cov[2, 2] + cov[3, 3]), 0.0))
    return LockInResult(
        X=complex(c, -s),
        X_err=X_err,
        offset=float(coef[0]),
        drift=float(coef[1]),
        residual_rms=math.sqrt(s2),
        n=int(t.size),
    )


def dynamic_response_from_series(
    time, separation, force, frequency, *, periods=4, metadata=None
) -> DynamicResponse:
    """G', G'' against mean separation from an oscillated approach (time series, SI).

    Parameters
    ----------
    time : array_like [s]
    separation : array_like [m]
        Measured separation D(t) (slow approach plus the oscillation).
    force : array_like [N]
        Measured force F(t), positive repulsive.
    frequency : float
        Oscillation frequency [Hz].
    periods : int
        Whole periods per window (>= 1); windows do not overlap.
    metadata : mapping, optional
        Passed to the :class:`DynamicResponse` (radius, viscosity, ...).

    Returns
    -------
    DynamicResponse
        One point per window, sorted by distance; errors propagated to first
        order from the two lock-ins (independent noise on D and F).
    """
    t = np.asarray(time, dtype=float)
    D = np.asarray(separation, dtype=float)
    F = np.asarray(force, dtype=float)
    if not (t.shape == D.shape == F.shape) or t.ndim != 1:
        raise FitError("time, separation and force must be 1-D arrays of equal length")
    if not isinstance(periods, int) or periods < 1:
        raise FitError(f"periods must be an integer >= 1, got {periods!r}")
    if np.any(np.diff(t) <= 0):
        raise FitError("time must increase strictly")
    T = periods / float(frequency)
    n_win = int(math.floor((t[-1] - t[0]) / T * (1 + 1e-9)))
    if n_win < 1:
        raise FitError(
            f"the series covers {(t[-1] - t[0]) * frequency:.3g} periods; a window needs {periods}"
        )
    dist, Gs, Gerr_s, Gerr_l, amps = [], [], [], [], []
    for k in range(n_win):
        t0 = t[0] + k * T
        sel = (t >= t0 - 1e-12 * T) & (t < t0 + T * (1 - 1e-9))
        if k == n_win - 1:
            sel = (t >= t0 - 1e-12 * T) & (t <= t0 + T * (1 + 1e-9))
        dl = lock_in(t[sel], D[sel], frequency)
        fl = lock_in(t[sel], F[sel], frequency)
        if dl.amplitude <= 3 * dl.X_err:
            raise FitError(
                f"window {k}: the separation oscillation ({dl.amplitude:.3g} m) is "
                f"not above its noise ({dl.X_err:.3g} m); check the frequency"
            )
        G = -fl.X / dl.X
        # first-order propagation of independent errors on the parts of X_F and X_D
        err = math.hypot(fl.X_err, abs(G) * dl.X_err) / abs(dl.X)
        dist.append(dl.offset)
        Gs.append(G)
        Gerr_s.append(err)
        Gerr_l.append(err)
        amps.append(dl.amplitude)
    order = np.argsort(dist)
    Gs = np.asarray(Gs)[order]
    return DynamicResponse(
        distance=np.asarray(dist)[order],
        storage=Gs.real,
        loss=Gs.imag,
        frequency=float(frequency),
        storage_err=np.asarray(Gerr_s)[order],
        loss_err=np.asarray(Gerr_l)[order],
        amplitude=float(np.median(amps)),
        metadata=dict(metadata or {}),
    )
