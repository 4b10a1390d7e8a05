"""Fringe detection and tracing on synthetic FECO frames with exactly known line centres.

Every frame is rendered here from line centres x_k(row, t) that are known to
sub-pixel precision: pixel-integrated Gaussian or Lorentzian lines on a sloped,
curved background, Poisson (shot) plus Gaussian read noise, 16-bit quantisation.
Line k sits at x0 + (alternating spacings s1, s2) + a(t) (row - c)^2 + shift(t)
(+ a dimple), so a traced position can be compared with the truth of the line
its label must belong to.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf

from ehd_pipeline.errors import FringeError
from ehd_pipeline.feco import fringes as fr
from ehd_pipeline.feco.fringes import FringeTrace, Peaks, detect_peaks, trace_fringes

N_ROWS, N_PX = 240, 360
S1, S2 = 26.0, 32.0  # alternating fringe spacings [px]
KS = np.arange(-12, 22)  # physical line ids (consecutive orders)


def _profile(cols, x0, fwhm, kind):
    """Pixel-integrated line of unit peak height centred at x0 (broadcast)."""
    if kind == "gauss":
        s = fwhm / (2 * np.sqrt(2 * np.log(2)))
        a = (cols - 0.5 - x0) / (np.sqrt(2) * s)
        b = (cols + 0.5 - x0) / (np.sqrt(2) * s)
        return 0.5 * (erf(b) - erf(a)) * np.sqrt(2 * np.pi) * s
    g = fwhm / 2
    return (np.arctan((cols + 0.5 - x0) / g) - np.arctan((cols - 0.5 - x0) / g)) * g


def _render(
    truth, n_px=N_PX, *, fwhm=4.0, amp=1500.0, bg=300.0, slope=0.3, read=3.0, seed=0, kind="gauss"
):
    """One uint16 frame from line centres truth (n_rows, n_lines) [px] (NaN = no line)."""
    rng = np.random.default_rng(seed)
    n_rows = truth.shape[0]
    cols = np.arange(n_px, dtype=float)
    img = np.empty((n_rows, n_px))
    img[:] = bg + slope * cols + 0.1 * bg * np.sin(np.pi * cols / n_px)
    for k in range(truth.shape[1]):
        x0 = truth[:, k]
        ok = np.isfinite(x0) & (x0 > -3 * fwhm) & (x0 < n_px + 3 * fwhm)
        if ok.any():
            img[ok] += amp * _profile(cols[None, :], x0[ok, None], fwhm, kind)
    img = rng.poisson(img).astype(float) + rng.normal(0.0, read, img.shape)
    return np.clip(np.round(img), 0, 65535).astype(np.uint16)


def _lines(n_t, centre, curv, shift, dimple=None, n_rows=N_ROWS, x0=40.0):
    """True centres X (n_t, n_rows, len(KS)) [px]."""
    base = np.where(KS % 2 == 0, (KS // 2) * (S1 + S2), (KS // 2) * (S1 + S2) + S1)
    r = np.arange(n_rows) - centre
    X = np.empty((n_t, n_rows, KS.size))
    for t in range(n_t):
        prof = curv[t] * r**2
        if dimple is not None:
            depth, width = dimple[t]
            prof = prof + depth * np.exp(-((r / width) ** 2))
        # fringes at longer wavelength shift a little more (lower order)
        X[t] = x0 + base[None, :] + prof[:, None] + shift[t] * (1 + 0.0005 * base[None, :])
    return X


def _stack(X, **kw):
    return np.stack([_render(X[t], seed=100 + t, **kw) for t in range(X.shape[0])])


def _check(tr: FringeTrace, X, *, skip=(), min_coverage=0.97):
    """Every traced point belongs to the right physical line; visible lines are traced."""
    ref, c = tr.reference_frame, tr.centre_row
    margin = fr._edge_margin(4.0)
    lab0 = int(np.nonzero(tr.labels == 0)[0][0])
    p0 = tr.position[ref, c, lab0]
    assert np.isfinite(p0)
    k0 = int(np.argmin(np.abs(X[ref, c] - p0)))
    # label 0 is the leftmost fringe detectable at the centre row of the reference frame
    inside = X[ref, c] >= margin + 0.5
    assert k0 == int(np.nonzero(inside)[0][0])
    pulls, n_vis, n_seen = [], 0, 0
    for li, lab in enumerate(tr.labels):
        k = k0 + lab
        p = tr.position[:, :, li]
        e = tr.position_err[:, :, li]
        seen = np.isfinite(p)
        seen[list(skip)] = False
        if not 0 <= k < KS.size:
            assert not seen.any(), f"label {lab} traced but no such line"
            continue
        truth = X[:, :, k]
        # a fringe outside the window is NaN, never another fringe
        outside = (truth < 0) | (truth > N_PX - 1)
        assert not (np.isfinite(p) & outside).any(), f"label {lab} traced outside the window"
        pulls.append(((p - truth) / e)[seen])
        vis = (truth > margin + 2) & (truth < N_PX - margin - 3)
        vis[list(skip)] = False
        n_vis += vis.sum()
        n_seen += (vis & seen).sum()
    pulls = np.concatenate(pulls)
    assert pulls.size > 1000
    # no mislabelled point (one spacing is hundreds of sigma), errors honest
    assert np.max(np.abs(pulls)) < 6.0
    assert np.mean(np.abs(pulls) < 3.0) > 0.99
    assert 0.75 < np.std(pulls) < 1.3
    assert n_seen / n_vis > min_coverage
    return k0


# ----------------------------------------------------------------------------- detection
@pytest.mark.parametrize("kind", ["gauss", "lor"])
@pytest.mark.parametrize("smooth", [0.0, 1.0])
def test_position_error_and_bias_on_subpixel_offsets(kind, smooth):
    n_rows = 600
    offsets = np.array([0.0, 0.13, 0.27, 0.41, 0.5, 0.66, 0.83, 0.95])
    x_true = 30.3 + 40.0 * np.arange(offsets.size) + offsets
    truth = np.tile(x_true, (n_rows, 1))
    ratios, biases = [], []
    for amp, bg in ((600.0, 300.0), (4000.0, 50.0)):  # read- and shot-noise dominated
        im = _render(truth, fwhm=4.0, amp=amp, bg=bg, seed=7, kind=kind)
        p = detect_peaks(im, fringe_width=4.0, smooth_rows=smooth)
        assert isinstance(p, Peaks)
        # every line in every row; at most a stray 5-sigma noise peak or two besides
        assert 0 <= len(p) - n_rows * offsets.size <= 2
        for x0 in x_true:
            sel = np.abs(p.position - x0) < 2
            assert sel.sum() == n_rows
            d = p.position[sel] - x0
            # rows smoothed along the slit are correlated: use every 4th for the scatter
            d = d[::4] if smooth else d
            ratios.append(np.median(p.position_err[sel]) / np.std(d))
            biases.append(abs(np.mean(p.position[sel] - x0)))
            assert np.all(np.abs(p.amplitude[sel] / amp - 1) < 0.3)
    ratios = np.array(ratios)
    assert np.all((ratios > 1 / 1.5) & (ratios < 1.5)), ratios
    assert max(biases) < 0.05, biases


def test_detect_blank_and_noise_frames():
    flat = np.full((64, 200), 1234, dtype=np.uint16)
    assert len(detect_peaks(flat, fringe_width=4.0)) == 0
    assert len(detect_peaks(flat)) == 0
    rng = np.random.default_rng(3)
    noise = np.clip(rng.poisson(400.0, (256, 360)) + rng.normal(0, 3, (256, 360)), 0, None)
    p = detect_peaks(noise.astype(np.uint16), fringe_width=4.0)
    assert len(p) <= 3  # 5 sigma over ~9e4 candidate maxima
    with pytest.raises(FringeError):
        detect_peaks(np.zeros((4, 4, 4)))


@pytest.mark.parametrize("fwhm", [3.0, 6.0])
def test_fringe_width_estimate(fwhm):
    truth = np.tile(30.0 + 37.3 * np.arange(8), (128, 1))
    im = _render(truth, fwhm=fwhm, seed=2)
    est = fr._estimate_width(im.astype(np.float32))
    assert abs(est / fwhm - 1) < 0.15


def test_saturated_samples_left_out():
    truth = np.tile(30.4 + 40.0 * np.arange(8), (100, 1))
    im = _render(truth, amp=3000.0, bg=200.0, seed=5).astype(np.int64)
    im = np.minimum(im, 2600).astype(np.uint16)  # flat tops: clipped lines
    p = detect_peaks(im, fringe_width=4.0)
    for x0 in truth[0]:
        sel = np.abs(p.position - x0) < 2
        assert sel.sum() >= 95
        assert abs(np.mean(p.position[sel]) - x0) < 0.05


# ----------------------------------------------------------------------------- tracing
@pytest.mark.slow
def test_trace_moving_curved_stack_keeps_labels():
    """Fringes move by ~2 spacings over the stack, new ones enter from the left, the slit
    ends shift by more than a spacing (fringes cross their neighbours' centre columns and
    leave the window on the right, others enter on the left)."""
    n_t, c = 10, 110
    X = _lines(n_t, c, np.full(n_t, 0.004), 7.0 * (n_t - 1 - np.arange(n_t)))
    calls = []
    tr = trace_fringes(_stack(X), progress=lambda d, t: calls.append((d, t)))
    assert tr.reference_frame == n_t - 1
    assert abs(tr.centre_row - c) <= 2
    assert tr.frame_flags == ("",) * n_t
    assert tr.position.shape == (n_t, N_ROWS, tr.labels.size)
    assert np.all(np.diff(tr.labels) == 1)
    assert calls[-1] == (n_t, n_t) and len(calls) == n_t
    assert np.all(tr.n_peaks > 1000)
    k0 = _check(tr, X)
    # the same physical line keeps its label while moving by two spacings: label 0
    # is traced at the centre row in every frame, the entering ones get negative labels
    assert np.all(np.isfinite(tr.position[:, c, tr.labels == 0]))
    assert tr.labels.min() <= -2
    assert not tr.position.flags.writeable
    assert k0 >= 0


@pytest.mark.slow
def test_trace_dimple_and_given_centre_row():
    """A dimple: in the earlier frames the centre is further apart than a ring around it."""
    n_t, c = 8, 120
    depth = np.linspace(18.0, 0.0, n_t)  # reference (last) frame: no dimple
    X = _lines(
        n_t,
        c,
        np.full(n_t, 0.002),
        4.0 * (n_t - 1 - np.arange(n_t)),
        dimple=[(d, 25.0) for d in depth],
    )
    frames = _stack(X)
    tr = trace_fringes(frames)
    assert abs(tr.centre_row - c) <= 2
    _check(tr, X)
    # the dimpled frame: the ring (row c +- 30) sits at a smaller column than the centre
    lab = int(np.nonzero(tr.labels == 3)[0][0])
    assert tr.position[0, c, lab] > tr.position[0, c + 30, lab] + 5
    tr2 = trace_fringes(frames, centre_row=c + 10)
    assert tr2.centre_row == c + 10
    _check(tr2, X)


@pytest.mark.slow
def test_blank_frame_and_jump_are_flagged_and_linking_recovers():
    n_t, c = 9, 110
    shift = 5.0 * (n_t - 1 - np.arange(n_t))
    shift[5] += 0.5 * (S1 + S2) / 2  # a jump of half a spacing, one frame only
    X = _lines(n_t, c, np.full(n_t, 0.003), shift)
    frames = _stack(X)
    rng = np.random.default_rng(11)
    frames[3] = np.clip(rng.poisson(300.0, frames[3].shape), 0, 65535).astype(np.uint16)
    tr = trace_fringes(frames)
    assert tr.frame_flags[3].startswith("blank")
    assert tr.frame_flags[5].startswith("lost")
    assert all(f == "" for i, f in enumerate(tr.frame_flags) if i not in (3, 5))
    assert np.all(np.isnan(tr.position[[3, 5]]))
    _check(tr, X, skip=(3, 5))
    # max_shift in px: the first frame after the reference moved by 5 px (nothing to
    # extrapolate from yet), above 3 px -> lost, and so is everything linked to it
    sub = frames[[6, 7, 8]]
    assert trace_fringes(sub, max_shift=8.0).frame_flags == ("", "", "")
    flags = trace_fringes(sub, max_shift=3.0).frame_flags
    assert flags[2] == "" and flags[1].startswith("lost") and flags[0].startswith("lost")


def test_centre_row_of_flat_contact():
    """A flat contact region (rows 90-150): the centre is its midpoint."""
    r = np.arange(N_ROWS) - 120
    prof = 0.004 * np.maximum(np.abs(r) - 30, 0) ** 2
    base = 40.0 + np.where(KS % 2 == 0, (KS // 2) * (S1 + S2), (KS // 2) * (S1 + S2) + S1)
    X = (base[None, None, :] + prof[None, :, None]).repeat(2, axis=0)
    tr = trace_fringes(_stack(X))
    assert abs(tr.centre_row - 120) <= 3


def test_bad_arguments():
    X = _lines(2, 100, np.full(2, 0.003), np.zeros(2))
    frames = _stack(X)
    with pytest.raises(FringeError, match="reference_frame"):
        trace_fringes(frames, reference_frame=5)
    with pytest.raises(FringeError, match="centre_row"):
        trace_fringes(frames, centre_row=N_ROWS)
    blank = np.full((2, 64, 200), 500, dtype=np.uint16)
    with pytest.raises(FringeError, match="reference frame"):
        trace_fringes(blank)
