"""From a FECO image stack to film-thickness profiles h(x, t).

The one-way chain of :func:`feco_profiles`::

    FecoStack --fringes.trace_fringes--> FringeTrace (sub-pixel columns, labels; the time
              link between frames is only a hint; one member of beta/gamma doublets)
              --calibration--> fringe wavelengths lambda_k(t, x) and their errors
              --contact frame--> lambda_n^0 per fringe, orders n, mica thickness; the
                odd/even contact test (_contact.check_contact); the mica along the slit
                (_contact.mica_profile, corrected row by row when non-uniform)
              --_orders.assign_orders--> each frame's integer order offset from the
                agreement of its odd and even fringes (flagged when none fits)
              --interferometer.thickness--> D_k(t, x) per fringe, referenced to each
                order's own contact wavelength
              --weighted mean over fringes--> h(t, x) +- h_err  -> FilmProfiles

Assumptions, stated once:

* The reference frame (``reference_frame``, by default the last one: an
  approach ends in contact; or ``reference_file`` / ``reference=``: a frame from
  elsewhere) has the surfaces in contact (D = 0) at the centre row; the odd/even
  test of :mod:`ehd_pipeline.feco._contact` checks it (a gap beyond 2 nm + 3 sigma
  refuses the stack unless ``reference_check="warn"``). ``lambda_n^0`` is the
  vertex of a parabola fitted to the fringe over ``contact_rows`` rows either side
  of the centre row: on a rigid contact the gap grows as x^2/2R off the centre,
  and on a flattened one the parabola is flat.
* The mica thickness varies smoothly along the slit (uniform, wedge, bend): it
  is measured in the contact frame row by row and, where significant, each
  fringe is referred to the centre row's mica. Fringes that enter the window
  only later get their contact wavelength from the fitted mica thickness (the
  local silver phase and the model's contact mismatch taken from the nearest
  measured order).
* Each fringe gives its own D; they are combined by inverse-variance weights
  (peak-position error and model error). Their scatter is checked against their
  errors (the Birge ratio): a point whose fringes disagree by more than
  ``consistency`` standard deviations (and more than ``consistency_floor``) is
  not averaged into a wrong number but flagged ``inconsistent`` and left NaN. A
  point below ``-NEGATIVE_LIMIT`` (3 nm) is flagged ``negative`` and left NaN.
* ``h_err`` = sqrt((statistical error x max(1, Birge ratio))^2 + model_error(h)^2),
  the model error ``sqrt((0.05 nm)^2 + (0.3 % h)^2)`` of :mod:`._orders` (common to
  the fringes, not averaged down); the calibration's residuals are reported in
  ``info`` (``calibration_residual_rms_m``, ``calibration_held_out_rms_m``).
* Frames showing two states (a double exposure: > 1.6 x the median number of
  peaks; merged fringes: line-fit chi^2 ratio > 5 x the median) are flagged.

The SFA's own time series (motor position, force, ...) are read from
``<stem>.series.csv`` beside the stack's first file when it exists (the
format of :mod:`ehd_pipeline.io.sfa_csv`), so that the profiles carry what an
EHD fit needs.

Slit positions become the lateral coordinate x = (row - centre_row) *
pixel_size (signed; ``metadata["coordinate"] = "lateral"``), which the SFA fit
folds to |x|.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data import FilmProfiles
from ..errors import CalibrationError, ConfigError, FringeError
from ._contact import check_contact, mica_profile, wavelength_shift_of_mica
from ._orders import NEGATIVE_LIMIT, assign_orders, model_error
from .optics import _real_index

__all__ = ["FLAGS", "FecoResult", "feco_profiles", "interferometer_from_config"]

#: Point flags of :attr:`FecoResult.flags` (bit values).
FLAGS = {"no_fringe": 1, "inconsistent": 2, "frame_flagged": 4, "negative": 8, "reference_gap": 16}


@dataclass(frozen=True)
class FecoResult:
    """The profiles and everything they came from.

    Attributes
    ----------
    profiles : FilmProfiles
        h(t, x) [m], NaN where not resolved, with ``h_err`` [m].
    trace : FringeTrace
        The traced fringes (columns [px]).
    contact : ContactFit
        Orders, contact wavelengths [m] and mica thickness [m] of the contact frame.
    orders : ndarray of int, shape (n_labels,)
        Fringe order of each trace label.
    wavelength, wavelength_err : ndarray, shape (n_t, n_slit, n_labels)
        Fringe wavelengths [m] and their 1-sigma errors [m].
    thickness, thickness_err : ndarray, shape (n_t, n_slit, n_labels)
        D from each fringe [m] and its error [m].
    flags : ndarray of uint8, shape (n_t, n_slit)
        Bit mask of :data:`FLAGS` per point (0 = resolved).
    birge_ratio : ndarray, shape (n_t, n_slit)
        sqrt(chi^2 / dof) of the fringes' agreement (NaN with one fringe).
    calibration : WavelengthCalibration
    info : mapping
        Warnings, the contact test (``reference_gap_m``, ...), the per-frame
        order offsets (``order_offsets``), the calibration's residuals.
    stack : FecoStack
        The stack it was traced from (frames memory-mapped, not copied).
    """

    profiles: FilmProfiles
    trace: Any
    contact: Any
    orders: np.ndarray
    wavelength: np.ndarray
    wavelength_err: np.ndarray
    thickness: np.ndarray
    thickness_err: np.ndarray
    flags: np.ndarray
    birge_ratio: np.ndarray
    calibration: Any = None
    info: Mapping[str, Any] = field(default_factory=dict)
    stack: Any = None

    def film_profiles(self, **overrides) -> list:
        """``[FilmProfiles]`` as the loader returns them (format ``feco-stack``).

        ``overrides``: metadata in SI units (keys of :data:`ehd_pipeline.data.METADATA`).
        """
        _check_overrides(overrides, self.profiles.metadata.get("path"))
        meta = {k: v for k, v in overrides.items() if v is not None}
        meta.update({"format": "feco-stack", "index": 0})
        return [self.profiles.with_metadata(**meta)]

    def summary(self) -> dict:
        """A JSON-able digest: sizes, orders, mica thickness, resolved fraction, flags."""
        h = self.profiles.h
        counts = {k: int(np.count_nonzero(self.flags & bit)) for k, bit in FLAGS.items()}
        return {
            "frames": int(h.shape[0]),
            "positions": int(h.shape[1]),
            "resolved_fraction": float(np.isfinite(h).mean()),
            "orders": [int(n) for n in self.orders],
            "mica_thickness_m": float(self.contact.mica_thickness),
            "reference_frame": (
                None if self.trace.reference_frame is None else int(self.trace.reference_frame)
            ),
            "centre_row": int(self.trace.centre_row),
            "h_min_m": _nanstat(np.nanmin, h),
            "h_max_m": _nanstat(np.nanmax, h),
            "median_h_err_m": _nanstat(np.nanmedian, self.profiles.h_err),
            "flagged_points": counts,
            "flagged_frames": {i: f for i, f in enumerate(self.trace.frame_flags) if f},
            **dict(self.info),
        }


def _nanstat(fn, a):
    a = np.asarray(a)
    return float(fn(a)) if np.isfinite(a).any() else None


def interferometer_from_config(config: Mapping | None):
    """The thickness model named by a sidecar's ``interferometer`` section.

    ``{model: symmetric, medium, mica}`` -> :class:`SymmetricInterferometer`;
    ``{model: multilayer, medium, mica, silver_thickness, films: [{material,
    thickness}], film_side}`` -> :class:`MultilayerInterferometer`. Without a
    section: symmetric mica in water (said in the result's ``info``).
    """
    from .dispersion import index_from_config
    from .optics import MultilayerInterferometer, SymmetricInterferometer

    cfg = dict(config or {"model": "symmetric", "medium": "water"})
    model = cfg.pop("model", "symmetric")
    for key in ("medium", "mica", "backing"):
        if key in cfg:
            cfg[key] = index_from_config(cfg[key], f"interferometer.{key}")
    if model == "symmetric":
        unknown = set(cfg) - {"medium", "mica", "silver_thickness", "backing"}
        if unknown:
            raise ConfigError(
                f"interferometer: keys {sorted(unknown)} do not apply to the "
                "symmetric model (allowed: medium, mica, silver_thickness, "
                "backing)"
            )
        return SymmetricInterferometer(**cfg)
    if model == "multilayer":
        films = tuple(
            (
                index_from_config(f["material"], f"interferometer.films[{i}].material"),
                float(f["thickness"]),
            )
            for i, f in enumerate(cfg.pop("films", ()))
        )
        return MultilayerInterferometer(films=films, **cfg)
    raise ConfigError(
        f"interferometer: model {model!r} is unknown; use 'symmetric' or 'multilayer'"
    )


def _contact_wavelengths(lam, lam_err, centre, half):
    """Vertex of a parabola through lambda(row) near the centre row, per label.

    lam, lam_err: (n_slit, n_labels). Returns (lambda0, lambda0_err), NaN for
    labels not seen on enough rows there.
    """
    n_slit, n_lab = lam.shape
    lo, hi = max(0, centre - half), min(n_slit, centre + half + 1)
    x = np.arange(lo, hi) - centre
    out = np.full(n_lab, np.nan)
    err = np.full(n_lab, np.nan)
    for k in range(n_lab):
        y, s = lam[lo:hi, k], lam_err[lo:hi, k]
        ok = np.isfinite(y) & np.isfinite(s) & (s > 0)
        if ok.sum() < 5:  # too few rows for a parabola
            if np.isfinite(lam[centre, k]):
                out[k], err[k] = lam[centre, k], lam_err[centre, k]
            continue
        w = 1.0 / s[ok]
        A = np.vstack([np.ones(ok.sum()), x[ok], x[ok] ** 2]).T
        coef, *_ = np.linalg.lstsq(A * w[:, None], y[ok] * w, rcond=None)
        cov = np.linalg.pinv((A * w[:, None]).T @ (A * w[:, None]))
        a, b, c = coef
        if c > 0 and abs(b / (2 * c)) <= half:  # a minimum inside the window
            x0 = -b / (2 * c)
            g = np.array([1.0, x0, x0**2])  # d(vertex)/d(a,b,c) at fixed x0
            out[k] = a - b * b / (4 * c)
        else:  # flat (or noisy): the centre value
            g = np.array([1.0, 0.0, 0.0])
            out[k] = a
        err[k] = float(np.sqrt(max(g @ cov @ g, 0.0)))
    return out, err


def _extend_contact(contact, orders, interferometer):
    """A ContactFit that also covers orders the contact frame did not show.

    Their contact wavelength solves the contact resonance of the fitted mica
    thickness T, ``2 mu_mica(lambda) T / lambda + eps(lambda) = n`` (eps: the
    silver's excess phase, zero for ideal mirrors), plus the model's residual
    at the nearest measured order. Models whose thickness needs only T (the
    multilayer) are returned unchanged.
    """
    have = np.asarray(contact.orders)
    missing = np.setdiff1d(orders, have)
    if missing.size == 0 or not hasattr(interferometer, "mirror_phase"):
        return contact
    mica = getattr(interferometer, "mica", "mica")
    T = float(contact.mica_thickness)

    def resonance(n):
        lam = np.full(np.shape(n), float(np.median(contact.wavelengths * have)))
        lam = lam / np.asarray(n, float)
        for _ in range(50):  # fixed point: lambda = 2 mu T / (n - eps)
            # orders whose contact wavelength leaves the index models' range stay NaN
            lam = np.where((lam > 360e-9) & (lam < 880e-9), lam, np.nan)
            new = np.full(lam.shape, np.nan)
            f = np.isfinite(lam)
            new[f] = (
                2
                * _real_index(mica, lam[f])
                * T
                / (np.asarray(n, float)[f] - interferometer.mirror_phase(lam[f]))
            )
            if not np.any(np.abs(new - lam) >= 1e-16):
                break
            lam = new
        return new

    lam_have = np.asarray(contact.wavelengths, float)
    offset = lam_have - resonance(have)
    nearest = np.abs(missing[:, None] - have[None, :]).argmin(1)
    new = resonance(missing) + offset[nearest]
    orders_all = np.concatenate([have, missing])
    lam_all = np.concatenate([lam_have, new])
    order = np.argsort(lam_all)
    return replace(
        contact,
        orders=orders_all[order].astype(int),
        wavelengths=lam_all[order],
        residual=np.concatenate([contact.residual, np.full(missing.size, np.nan)])[order],
    )


def feco_profiles(
    stack,
    *,
    calibration=None,
    interferometer=None,
    reference_frame=None,
    centre_row=None,
    contact_rows: int = 6,
    consistency: float = 5.0,
    consistency_floor: float = 1e-9,
    fringe_width=None,
    threshold: float = 5.0,
    max_thickness: float = 2e-6,
    reference_check=None,
    reference=None,
    progress=None,
) -> FecoResult:
    """Film-thickness profiles h(x, t) from a FECO image stack.

    Parameters
    ----------
    stack : FecoStack
        The frames and their sidecar (see :mod:`ehd_pipeline.feco.images`).
    calibration : WavelengthCalibration, optional
        Column pixel -> wavelength [m]; default the stack's own (sidecar).
    interferometer : SymmetricInterferometer or MultilayerInterferometer, optional
        Default from the sidecar's ``interferometer`` section.
    reference_frame : int, optional
        The contact frame (D = 0 at the centre row); default the sidecar's
        ``reference_frame`` (itself defaulting to -1, the last frame).
    centre_row : int, optional
        Row of the contact centre; default the sidecar's, else found by the tracer.
    contact_rows : int
        Half-width [rows] of the parabola fit that gives the contact wavelengths.
    consistency : float
        Largest accepted deviation of one fringe's D from the mean, in its
        standard deviations (together with ``consistency_floor`` [m]).
    fringe_width, threshold
        Passed to :func:`~ehd_pipeline.feco.fringes.trace_fringes`.
    max_thickness : float
        Largest D [m] the per-frame order search considers (see
        :mod:`ehd_pipeline.feco._orders`); frames beyond it are flagged.
    reference : FecoStack or ndarray, optional
        The contact (reference) frame from elsewhere: another stack (its frame
        ``reference_file_frame`` of the sidecar, default 0) or a 2-D frame; default
        the sidecar's ``reference_file`` (a TIFF/PNG beside it) if given, else the
        frame ``reference_frame`` of this stack. An external reference is traced
        first and dropped from the outputs (``trace.reference_frame`` is then None,
        ``info["reference"]`` names it).
    reference_check : {"flag", "warn"}, optional
        What a reference frame that fails the odd/even contact test
        (:mod:`ehd_pipeline.feco._contact`) does: ``"flag"`` (default; the
        sidecar's ``reference_check``) refuses to report thicknesses relative to
        it (FringeError), ``"warn"`` keeps them with a warning. The test's gap and
        error are in ``info`` (``reference_gap_m``, ``reference_gap_err_m``).
    progress : callable(done, total), optional
        Called after each traced frame.

    Returns
    -------
    FecoResult

    Raises
    ------
    CalibrationError
        No wavelength calibration given or in the sidecar.
    FringeError
        No fringe in the reference frame's centre row, or contact orders that
        cannot be assigned.
    """
    from .fringes import trace_fringes

    side = dict(getattr(stack, "sidecar", None) or {})
    cal = calibration if calibration is not None else getattr(stack, "calibration", None)
    if cal is None:
        raise CalibrationError(
            f"{_where(stack)}: no wavelength calibration; give one "
            "(--calibration CAL, or 'calibration' in the sidecar)"
        )
    interf = interferometer or interferometer_from_config(side.get("interferometer"))
    ref = side.get("reference_frame", -1) if reference_frame is None else reference_frame
    external = _external_reference(stack, side, reference)
    n_t = stack.frames.shape[0]
    frames = stack.frames
    if external is not None:  # the contact frame from elsewhere, traced first
        frames = _Prepended(stack.frames, external["image"])
        ref = 0
        n_t += 1
    if not -n_t <= int(ref) < n_t:
        raise ConfigError(f"{_where(stack)}: reference_frame {ref} is outside the {n_t} frames")
    ref = int(ref) % n_t
    centre = side.get("centre_row") if centre_row is None else centre_row
    ref_check = (
        side.get("reference_check") or "flag" if reference_check is None else reference_check
    )
    if ref_check not in ("flag", "warn"):
        raise ConfigError(f"reference_check must be 'flag' or 'warn', got {ref_check!r}")

    # saturated (clipped peaks) or blank frames: flagged; the reference must be good
    quality = [
        stack.quality(i).reason if hasattr(stack, "quality") else ""
        for i in range(stack.frames.shape[0])
    ]
    if external is not None:
        quality = [""] + quality
    if quality[ref]:
        raise FringeError(
            f"{_where(stack)}: the reference frame {ref} is unusable "
            f"({quality[ref]}); choose another reference_frame (--reference)"
        )
    # unpolarised images: of every beta/gamma doublet keep the polarisation the mica model
    # is for (gamma, the higher index: the longer wavelength, unless the sidecar says beta)
    pol = side.get("polarisation") or "gamma"
    longer = "high" if float(cal.derivative(stack.frames.shape[2] / 2.0)) > 0 else "low"
    keep = longer if pol == "gamma" else ("low" if longer == "high" else "high")
    trace = trace_fringes(
        frames,
        reference_frame=ref,
        centre_row=centre,
        fringe_width=fringe_width,
        threshold=threshold,
        follow_jumps=True,
        doublets=keep,
        progress=progress,
    )
    pos, pos_err = trace.position, trace.position_err
    lam = cal(pos)
    lam_err = np.abs(cal.derivative(pos)) * pos_err
    direction = int(np.sign(np.nanmedian(cal.derivative(np.nanmedian(pos)))))
    c = int(trace.centre_row)

    lam0, lam0_err = _contact_wavelengths(lam[ref], lam_err[ref], c, contact_rows)
    present = np.isfinite(lam0)
    if present.sum() < 2:
        raise FringeError(
            f"{_where(stack)}: fewer than two fringes at the centre row {c} of "
            f"the reference frame {ref}; orders need two consecutive contact "
            "fringes (check reference_frame and centre_row)"
        )
    sort = np.argsort(lam0[present])
    contact = interf.fit_contact(lam0[present][sort])
    labels = np.asarray(trace.labels)
    lab_present = labels[present][sort]
    orders_present = np.asarray(contact.orders)
    lam0_err_present = lam0_err[present][sort]
    check = check_contact(interf, contact, lam0_err_present, reference_frame=ref)
    # orders follow adjacency: the contact fit's orders must be consecutive with the labels
    if np.any(np.diff(contact.orders) != -np.abs(np.diff(lab_present))):
        raise FringeError(
            f"{_where(stack)}: contact fringes are not consecutive orders "
            f"(labels {lab_present.tolist()}, orders {contact.orders.tolist()}): "
            "a fringe is missing in the reference frame"
        )
    k_first = lab_present[0]
    orders = (int(contact.orders[0]) - (labels - k_first) * direction).astype(int)

    # non-uniform mica, from the contact frame row by row: refer every fringe to the
    # centre row's mica (orders here are the time link's hint; the shift hardly depends
    # on the order, and is recomputed with the assigned orders below)
    mica = mica_profile(interf, contact, orders, lam[ref], lam_err[ref], c)
    lam_raw = lam
    if mica.significant:
        lam = lam_raw - wavelength_shift_of_mica(interf, contact, orders, lam_raw, mica.change)
        # the contact wavelengths again, from the corrected reference frame (the wedge
        # tilted its fringes, which moved the parabola's vertex)
        lam0, lam0_err = _contact_wavelengths(lam[ref], lam_err[ref], c, contact_rows)
        fin0 = present & np.isfinite(lam0)
        if fin0.sum() == present.sum():
            contact = interf.fit_contact(lam0[present][sort])
            lam0_err_present = lam0_err[present][sort]

    # double exposures (two states: about twice the peaks) and merged fringes (two close
    # states: lines a single line fits badly) are flagged, not resolved as one of them
    quality = list(quality)
    for i, why in enumerate(_exposure_flags(trace)):
        if why and not quality[i]:
            quality[i] = why

    # orders of every other frame on its own: the offset that makes its fringes agree
    pre_flags = [bool(f) or bool(q) for f, q in zip(trace.frame_flags, quality)]
    mu_med = float(
        np.nanmax(
            _real_index(interf.medium, np.array([float(np.nanmin(lam)), float(np.nanmax(lam))]))
        )
    )
    m_hi = int(np.ceil(2.0 * mu_med * max_thickness / float(np.nanmin(lam)))) + 1
    search = np.arange(int(orders.min()) - 2, int(orders.max()) + m_hi + 1)
    contact_search = _extend_contact(contact, search, interf)
    assignment = assign_orders(
        lam,
        lam_err,
        orders,
        contact_search,
        interf,
        reference_frame=ref,
        max_offset=m_hi,
        skip=pre_flags,
        hints=trace.link_notes,
    )
    if np.any(assignment.offsets):
        trace, labels = _relabel(trace, assignment.offsets, direction)
        pos, pos_err = trace.position, trace.position_err
        lam = cal(pos)
        lam_err = np.abs(cal.derivative(pos)) * pos_err
        orders = (int(contact.orders[0]) - (labels - k_first) * direction).astype(int)
        if mica.significant:
            lam = lam - wavelength_shift_of_mica(interf, contact, orders, lam, mica.change)
    contact_all = _extend_contact(contact, orders, interf)

    order_b = np.broadcast_to(orders, lam.shape)
    ok = np.isfinite(lam)
    D = np.full(lam.shape, np.nan)
    dDdl = np.full(lam.shape, np.nan)
    th = interf.thickness(lam[ok], order_b[ok], contact_all)
    D[ok] = th.thickness
    dDdl[ok] = th.dthickness_dwavelength
    # contact-wavelength error enters with (about) the opposite sensitivity
    l0_err = np.full(labels.size, np.nanmedian(lam0_err[present]))
    for n, e in zip(orders_present, lam0_err_present):
        l0_err[orders == n] = e
    D_stat = np.abs(dDdl) * np.hypot(lam_err, l0_err[None, None, :])
    if mica.significant:  # the mica correction's own error, common to the frames
        per_T = wavelength_shift_of_mica(interf, contact, orders, lam, np.ones(lam.shape[1]))
        D_stat = np.hypot(D_stat, np.abs(dDdl * per_T) * mica.change_err[None, :, None])
    D_err = np.hypot(D_stat, model_error(D))

    h, h_err, birge, flags = _combine(D, D_stat, D_err, consistency, consistency_floor)
    frame_flags = list(trace.frame_flags)
    for i, why in enumerate(quality):  # the root cause first, then the tracer's view
        if why:
            frame_flags[i] = f"{why}; {frame_flags[i]}" if frame_flags[i] else why
    for i, why in enumerate(assignment.flags):
        if why and not frame_flags[i]:
            frame_flags[i] = why
    if tuple(frame_flags) != tuple(trace.frame_flags):
        trace = replace(trace, frame_flags=tuple(frame_flags))
    for i, f in enumerate(frame_flags):
        if f:
            flags[i] |= FLAGS["frame_flagged"]
            h[i] = np.nan
            h_err[i] = np.nan
    if check.verdict == "not in contact" and ref_check == "flag":
        flags |= FLAGS["reference_gap"]
        h[:] = np.nan
        h_err[:] = np.nan
        raise FringeError(
            f"{_where(stack)}: {check.message}; no thickness is reported (set "
            "reference_check: warn in the sidecar to keep thicknesses relative "
            "to this frame)"
        )
    if external is not None:  # drop the borrowed reference frame again
        h, h_err, flags, birge = h[1:], h_err[1:], flags[1:], birge[1:]
        lam, lam_err, D, D_err = lam[1:], lam_err[1:], D[1:], D_err[1:]
        lc = trace.line_chi2
        trace = replace(
            trace,
            position=trace.position[1:],
            position_err=trace.position_err[1:],
            frame_flags=trace.frame_flags[1:],
            n_peaks=trace.n_peaks[1:],
            link_notes=tuple(trace.link_notes[1:]),
            line_chi2=None if lc is None else lc[1:],
            reference_frame=None,  # no frame of this stack is the reference
        )
        offsets = assignment.offsets[1:]
    else:
        offsets = assignment.offsets
    if not np.isfinite(h).any():
        raise FringeError(
            f"{_where(stack)}: no film thickness could be resolved in any frame"
            + (f" ({check.message})" if check.message else "")
        )

    x = (np.arange(stack.frames.shape[1]) - c) * float(stack.pixel_size)
    meta = dict(side.get("metadata") or {})
    meta.update({"coordinate": "lateral", "format": "feco"})
    sources = tuple(str(s) for s in getattr(stack, "sources", ()))
    if sources:
        meta["path"] = sources[0]
        shas = tuple(getattr(stack, "sha256", ()))
        if shas:
            meta["sha256"] = shas[0]
    # (an untested reference is said in info["reference_check"/"_message"], not warned about)
    warnings = [check.message] if check.verdict == "not in contact" else []
    info = {
        "interferometer": type(interf).__name__,
        "warnings": warnings,
        **check.to_dict(),
        "calibration_residual_rms_m": _finite_or_none(getattr(cal, "residual_rms", None)),
        "calibration_held_out_rms_m": _finite_or_none(getattr(cal, "held_out_rms", None)),
        "calibration_degree": int(getattr(cal, "degree", 0)) or None,
        "calibration_degree_selection": getattr(cal, "degree_selection", None),
        "order_offsets": {int(i): int(m) for i, m in enumerate(offsets) if m},
        "doublets": (
            None
            if trace.doublets is None
            else {"kept": pol, "pair_threshold_px": float(trace.doublets)}
        ),
        "reference": (
            {"file": external["file"], "frame": external["frame"]}
            if external is not None
            else {"frame": ref}
        ),
        "mica_non_uniform": mica.significant,
        "mica_change_range_m": [float(mica.change.min()), float(mica.change.max())],
        "contact_wavelengths_m": [float(v) for v in contact.wavelengths],
        "contact_orders": [int(n) for n in contact.orders],
    }
    meta["extra"] = {
        "feco_sources": list(sources),
        "feco_sha256": list(getattr(stack, "sha256", ())),
        "feco_mica_thickness_m": float(contact.mica_thickness),
        "feco_orders": [int(n) for n in orders],
        "feco_reference_frame": None if external is not None else ref,
        "feco_reference_file": None if external is None else str(external["file"]),
        "feco_centre_row": c,
        "feco_calibration": cal.to_dict() if hasattr(cal, "to_dict") else None,
        "feco_interferometer": side.get("interferometer")
        or {"model": "symmetric", "medium": "water"},
    }
    series = {}
    if sources:  # the SFA's time series beside the stack: <stem>.series.csv
        from ..io.sfa_csv import read_series

        sp = Path(sources[0]).with_name(Path(sources[0]).stem + ".series.csv")
        if sp.is_file():
            series = read_series(sp, sources[0])
            meta["extra"]["series_file"] = sp.name
    profiles = FilmProfiles(
        r=x, t=np.asarray(stack.times, float), h=h, h_err=h_err, series=series, metadata=meta
    )
    return FecoResult(
        profiles=profiles,
        trace=trace,
        contact=contact_all,
        orders=orders,
        wavelength=lam,
        wavelength_err=lam_err,
        thickness=D,
        thickness_err=D_err,
        flags=flags,
        birge_ratio=birge,
        calibration=cal,
        info=info,
        stack=stack,
    )


class _Prepended:
    """Frames ``[extra] + frames`` without copying ``frames`` (a memmap stays one)."""

    def __init__(self, frames, extra):
        self._frames, self._extra = frames, np.asarray(extra)

    def __len__(self):
        return len(self._frames) + 1

    def __getitem__(self, i):
        i = int(i) % len(self)
        return self._extra if i == 0 else self._frames[i - 1]


def _external_reference(stack, side, reference):
    """The contact frame from another stack or file: {"image", "file", "frame"} or None.

    ``reference``: a FecoStack (its frame ``side['reference_file_frame']`` or 0), a 2-D
    array, or None (then the sidecar's ``reference_file``/``reference_file_frame``).
    """
    frame = int(side.get("reference_file_frame") or 0)
    if reference is None:
        path = side.get("reference_file")
        if not path:
            return None
        from ..io.feco_stack import read_image_file

        data, _bits = read_image_file(path)
        if side.get("wavelength_axis") == "y":
            data = data.transpose(0, 2, 1)
        name = str(path)
    elif hasattr(reference, "frames"):
        data, name = reference.frames, str((getattr(reference, "sources", ()) or ("stack",))[0])
    else:
        data, name = (
            np.asarray(reference)[None] if np.ndim(reference) == 2 else np.asarray(reference),
            "array",
        )
    if not 0 <= frame < data.shape[0]:
        raise ConfigError(
            f"{_where(stack)}: reference_file_frame {frame} is outside the "
            f"{data.shape[0]} frame(s) of the reference {name}"
        )
    image = np.asarray(data[frame])
    if image.shape != tuple(stack.frames.shape[1:]):
        raise ConfigError(
            f"{_where(stack)}: the reference frame from {name} has shape "
            f"{image.shape}, the stack's frames {tuple(stack.frames.shape[1:])} "
            "(same camera, same region of interest needed)"
        )
    return {"image": image, "file": name, "frame": frame}


def trace_stack(path, *, sidecar=None, **options) -> FecoResult:
    """The documented entry point from a stack on disk to its traced profiles.

    Reads the frames (:func:`~ehd_pipeline.feco.images.load_feco_stack`) and runs
    :func:`feco_profiles`; nothing is cached: the caller keeps the result (its
    ``profiles``, ``trace`` and ``stack``) as long as it needs it.

    Parameters
    ----------
    path : str, Path or sequence
        The stack (multi-page TIFF, frame files or a folder).
    sidecar : str, Path or mapping, optional
        Default: found beside the stack.
    **options
        Keywords of :func:`feco_profiles`.
    """
    from .images import load_feco_stack

    return feco_profiles(load_feco_stack(path, sidecar), **options)


def load_profiles(path, **overrides) -> list:
    """``[FilmProfiles]`` of a FECO stack: what ``ehd_pipeline.load(stack.tif)`` returns.

    Parameters
    ----------
    path : str or Path
        The multi-page TIFF; its sidecar is found beside it.
    **overrides
        Metadata in SI units replacing or supplying the sidecar's (keys of
        :data:`ehd_pipeline.data.METADATA`).
    """
    _check_overrides(overrides, path)  # before the tracing, not after
    return trace_stack(path).film_profiles(**overrides)


def _check_overrides(overrides, source) -> None:
    from ..data import METADATA
    from ..errors import FormatError

    unknown = [k for k in overrides if k not in METADATA]
    if unknown:
        raise FormatError(
            f"unknown metadata override(s) {unknown}; known keys: {list(METADATA)}", source
        )


def _finite_or_none(v):
    return float(v) if v is not None and np.isfinite(v) else None


def _combine(D, D_stat, D_err, consistency, floor):
    """Inverse-variance mean over the last axis with a consistency check.

    ``D_stat``: the fringes' statistical errors (the weights, and the Birge-scaled
    statistical part of ``h_err``); ``D_err``: statistical and model error, which
    bounds the accepted disagreement. ``h_err = sqrt((stat * max(1, Birge))^2 +
    model_error(h)^2)``: the model error is common to the fringes and does not
    average down. Points below ``-NEGATIVE_LIMIT`` are flagged ``negative``.
    """
    ok = np.isfinite(D) & np.isfinite(D_err) & (D_err > 0) & np.isfinite(D_stat) & (D_stat > 0)
    w = np.where(ok, 1.0 / np.where(ok, D_err, 1.0) ** 2, 0.0)
    ws = np.where(ok, 1.0 / np.where(ok, D_stat, 1.0) ** 2, 0.0)
    n = ok.sum(-1)
    wsum = w.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, (w * np.where(ok, D, 0.0)).sum(-1) / wsum, np.nan)
        stat = np.where(n > 0, np.sqrt((w**2 / np.where(ok, ws, 1.0)).sum(-1)) / wsum, np.nan)
        dev = np.where(ok, np.abs(D - mean[..., None]), 0.0)
        chi2 = (w * dev**2).sum(-1)
        birge = np.where(n > 1, np.sqrt(chi2 / np.maximum(n - 1, 1)), np.nan)
        bad = np.any(ok & (dev > consistency * np.where(ok, D_err, np.inf)) & (dev > floor), -1)
        err = np.hypot(
            stat * np.where(np.isfinite(birge), np.maximum(birge, 1.0), 1.0), model_error(mean)
        )
        negative = (n > 0) & (mean < -NEGATIVE_LIMIT)
    flags = np.zeros(mean.shape, np.uint8)
    flags[n == 0] |= FLAGS["no_fringe"]
    flags[bad] |= FLAGS["inconsistent"]
    flags[negative] |= FLAGS["negative"]
    drop = bad | negative
    mean = np.where(drop, np.nan, mean)
    err = np.where(drop, np.nan, err)
    return mean, err, birge, flags


#: a frame with more than this times the stack's median number of peaks is a double exposure
DOUBLE_EXPOSURE_PEAKS = 1.6
#: a frame whose line fits' chi^2 ratio exceeds this times the stack's median (and 3) has
#: merged (unresolved double) fringes
MERGED_CHI2 = 5.0


def _exposure_flags(trace) -> list:
    """Per frame "" or why it shows two states at once (see the constants above)."""
    n_t = len(trace.frame_flags)
    out = [""] * n_t
    npk = np.asarray(trace.n_peaks, dtype=float)
    med = float(np.median(npk[npk > 0])) if np.any(npk > 0) else 0.0
    chi = np.asarray(trace.line_chi2 if trace.line_chi2 is not None else np.full(n_t, np.nan))
    med_chi = float(np.nanmedian(chi)) if np.isfinite(chi).any() else np.nan
    for i in range(n_t):
        if i == trace.reference_frame:
            continue
        if med > 0 and npk[i] > DOUBLE_EXPOSURE_PEAKS * med:
            out[i] = (
                f"double exposure: {int(npk[i])} peaks, {npk[i] / med:.1f} times the "
                "stack's median (two states in one frame)"
            )
        elif np.isfinite(chi[i]) and chi[i] > max(3.0, MERGED_CHI2 * med_chi):
            out[i] = (
                f"merged fringes: the line fits' chi^2 ratio is {chi[i]:.3g}, "
                f"{chi[i] / med_chi:.3g} times the stack's median (two close states "
                "blurred into one line)"
            )
    return out


def _relabel(trace, offsets, direction):
    """The trace with each frame's labels moved so that one label is one order in every
    frame: order_f(label) = order_ref(label) + offsets[f] -> label - offsets[f] * direction."""
    shift = -np.asarray(offsets, dtype=int) * int(direction)
    pad = int(np.abs(shift).max())
    n_t, n_slit, L = trace.position.shape
    pos = np.full((n_t, n_slit, L + 2 * pad), np.nan)
    err = np.full_like(pos, np.nan)
    for f in range(n_t):
        a = pad + int(shift[f])
        pos[f, :, a : a + L] = trace.position[f]
        err[f, :, a : a + L] = trace.position_err[f]
    used = np.isfinite(pos).any(axis=(0, 1))
    idx = np.nonzero(used)[0]
    lo, hi = int(idx[0]), int(idx[-1]) + 1
    labels = np.arange(int(trace.labels[0]) - pad, int(trace.labels[-1]) + pad + 1)[lo:hi]
    pos, err = pos[..., lo:hi], err[..., lo:hi]
    for a_ in (labels, pos, err):
        a_.setflags(write=False)
    return replace(trace, labels=labels, position=pos, position_err=err), labels


def _where(stack) -> str:
    src = getattr(stack, "sources", ())
    return str(src[0]) if src else "FECO stack"
