"""Preprocessing stages for AFM force curves, and pipelines of them.

A **stage** is registered with a name, an option table (defaults, SI units,
validation) and the stages it requires. A **pipeline** is a list of stage
specifications, e.g.::

    [{"stage": "force"}, {"stage": "split"},
     {"stage": "baseline", "options": {"fraction": 0.3}},
     {"stage": "velocity"}, {"stage": "contact", "options": {"method": "constant_compliance"}},
     {"stage": "separation"}]

(a bare name stands for the stage with its defaults). :func:`validate_pipeline`
checks names, options and order *before anything runs* (a stage listed before
one it requires is refused, naming both); the resolved pipeline (every option,
defaults included) is hashed (:func:`pipeline_hash`, sha256 of canonical JSON)
and the hash travels with every result.

Stages never modify the raw :class:`~ehd_pipeline.data.ForceCurve`; they
return a new :class:`PreparedCurve` holding the derived arrays.

Stages
------
``force``
    Force [N] = spring constant x deflection. ``spring_constant`` [N/m]
    overrides the file's value (a file that stores force is rescaled by
    k_new/k_file); ``sensitivity`` [m/V] recalibrates a deflection that the
    loader converted from volts with the file's sensitivity (metadata
    ``sensitivity``): deflection x s_new/s_file. Deflection *in volts* is
    converted by the loader (``ehd_pipeline.load(path, sensitivity=...)``).
    ``height`` chooses the base height (measured z sensor or piezo).
``split``
    Approach / retract masks: from the file's segment codes (0/1) where it has
    both, otherwise at the turning point of the piezo (the minimum of the base
    height, after a running mean over ``smooth`` points): approach up to and
    including it, retract after it. (The Igor .ibw file has all points in
    segment 0.)
``baseline``
    Offset and tilt fitted to the force against the base height in a far-field
    region, separately for approach and retract, with iterative 4-sigma
    clipping (``tilt="common"``: one tilt for both segments, one offset each;
    then the far-field drainage force, antisymmetric between approach and
    retract, is not absorbed into the tilts -- use it for multi-velocity
    fits). Region: ``region`` [m] (a height range, user set) or the
    ``fraction`` of each segment's height range farthest from the sample. The
    viscous drag on the cantilever body is an offset ``+c|v_a|`` on approach
    and ``-c|v_r|`` on retract; with both segments the offsets are split into
    the zero of force (subtracted) and the drag (``drag="keep"``: left in the
    force and reported as :attr:`BaselineResult.drag_coefficient` /
    ``drag_force_*``; ``"subtract"``: removed too). A drag is not a surface force.
    A linear tilt in height is equivalent to a linear drift in time within a
    constant-speed segment; but a drift *between* approach and retract shifts
    their offsets like a drag does and cannot be told from it: with drift, use
    ``drag="subtract"``.
``velocity``
    The actual sphere velocity dD/dt [m/s] = d(tip position)/dt = dh/dt +
    d(deflection)/dt (on approach: the base speed minus the cantilever's
    bending rate), and the base velocity dh/dt. Filter: a
    Savitzky-Golay derivative (local least-squares polynomial of degree
    ``polyorder`` over ``window`` points; its noise bandwidth is about
    ``rate / window``), applied to approach and retract separately so the
    turning point is not smeared; for non-uniform time steps the smoothed
    signal is differentiated with :func:`numpy.gradient`.
``contact``
    The tip position at contact, with a named method of
    :mod:`ehd_pipeline.analysis.contact` (its options are given flat beside
    ``method`` and ``segment``).
``separation``
    D = tip position - tip position at contact [m] (the sign convention of
    :mod:`ehd_pipeline.data`: positive out of contact).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from ..data import ForceCurve
from ..errors import ConfigError, FitError, MissingMetadataError
from . import contact as _contact
from ._options import Option, resolve_options

__all__ = [
    "Stage",
    "StageSpec",
    "BaselineFit",
    "BaselineResult",
    "PreparedCurve",
    "STAGES",
    "DEFAULT_PIPELINE",
    "register_stage",
    "validate_pipeline",
    "canonical_json",
    "pipeline_hash",
    "run_pipeline",
]

PIPELINE_SCHEMA_VERSION = 1


def _ro(a, dtype=float):
    if a is None:
        return None
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


# ----------------------------------------------------------------------------- data classes
@dataclass(frozen=True)
class BaselineFit:
    """Baseline of one segment: F = offset + slope (h - reference_height).

    Attributes
    ----------
    segment : str
    offset : float  [N] at ``reference_height``
    slope : float  [N/m] (0 with ``degree=0``)
    reference_height : float  [m]
    region : tuple of float  height range fitted [m]
    noise : float  white-noise level [N]: 1.4826 MAD of successive differences of the
        residuals / sqrt(2) (insensitive to a smooth force left in the region); used
        for the weights of fits
    n_points : int  points kept after clipping
    speed : float or None  |dh/dt| in the region [m/s]
    scatter : float  robust standard deviation (1.4826 MAD) of the residuals [N],
        including slow wobbles of the baseline; used by the contact methods
    """

    segment: str
    offset: float
    slope: float
    reference_height: float
    region: tuple[float, float]
    noise: float
    n_points: int
    speed: float | None
    scatter: float = float("nan")


@dataclass(frozen=True)
class BaselineResult:
    """What the baseline stage found and subtracted.

    Attributes
    ----------
    fits : mapping of str to BaselineFit
        By segment name ("approach", "retract").
    zero : float
        The offset subtracted as the zero of force [N] (besides each segment's tilt).
    drag : str
        "keep" or "subtract" (the option used).
    drag_coefficient : float or None
        Cantilever drag coefficient c [N s/m] from the offset difference
        (o_a - o_r)/(|v_a| + |v_r|); None with a single segment or unknown speeds.
    drag_force_approach, drag_force_retract : float or None
        The drag offsets [N] (+c|v_a|, -c|v_r|): kept in the force with
        ``drag="keep"``, subtracted with ``"subtract"``.
    """

    fits: Mapping[str, BaselineFit]
    zero: float
    drag: str
    drag_coefficient: float | None
    drag_force_approach: float | None
    drag_force_retract: float | None

    def noise(self, segment: str = "approach") -> float:
        """White-noise level of ``segment`` [N]."""
        fit = self.fits.get(segment) or next(iter(self.fits.values()))
        return fit.noise

    def scatter(self, segment: str = "approach") -> float:
        """Robust scatter of the baseline residuals of ``segment`` [N]."""
        fit = self.fits.get(segment) or next(iter(self.fits.values()))
        return fit.scatter

    def kept_offset(self, segment: str) -> float:
        """The drag offset left in the corrected force of ``segment`` [N] (0 if subtracted)."""
        if self.drag != "keep" or self.drag_coefficient is None:
            return 0.0
        return float(self.drag_force_approach if segment == "approach" else self.drag_force_retract)


@dataclass(frozen=True)
class StageSpec:
    """One resolved stage of a pipeline: its name and full option set."""

    name: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    def to_dict(self) -> dict:
        return {"stage": self.name, "options": dict(self.options)}


@dataclass(frozen=True, eq=False)
class PreparedCurve:
    """A force curve after preprocessing: the raw curve plus derived arrays.

    Attributes
    ----------
    curve : ForceCurve
        The raw curve (never modified).
    height : ndarray
        Base height used [m] (see the ``force`` stage).
    force : ndarray or None
        Corrected force [N], positive = repulsive.
    spring_constant : float or None
        [N/m] used for force <-> deflection.
    approach, retract : ndarray of bool or None
        Segment masks.
    baseline : BaselineResult or None
    velocity : ndarray or None
        Sphere velocity dD/dt [m/s] (negative on approach).
    piezo_velocity : ndarray or None
        Base velocity dh/dt [m/s].
    contact : ContactEstimate or None
    separation : ndarray or None
        D [m], positive out of contact.
    stages : tuple of StageSpec
        The resolved pipeline that produced this object.
    pipeline_hash : str
        sha256 of :func:`canonical_json` of ``stages``.
    done : tuple of str
        Stages run so far.
    info : mapping
        Per-stage details (e.g. the split method used, the turning index).
    """

    curve: ForceCurve
    height: np.ndarray
    force: np.ndarray | None = None
    spring_constant: float | None = None
    approach: np.ndarray | None = None
    retract: np.ndarray | None = None
    baseline: BaselineResult | None = None
    velocity: np.ndarray | None = None
    piezo_velocity: np.ndarray | None = None
    contact: Any = None
    separation: np.ndarray | None = None
    stages: tuple = ()
    pipeline_hash: str = ""
    done: tuple = ()
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("height", "force", "velocity", "piezo_velocity", "separation"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        for name in ("approach", "retract"):
            object.__setattr__(self, name, _ro(getattr(self, name), bool))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    @property
    def source(self) -> str:
        return str(self.curve.metadata.get("path", "?"))

    @property
    def deflection(self) -> np.ndarray:
        """Corrected deflection [m] = force / spring constant."""
        self._need("force")
        return _ro(self.force / self.spring_constant)

    @property
    def tip_position(self) -> np.ndarray:
        """height + corrected deflection [m] (the convention of :mod:`ehd_pipeline.data`)."""
        return _ro(self.height + self.deflection)

    @property
    def time(self) -> np.ndarray:
        return self.curve.time

    def mask(self, segment: str) -> np.ndarray:
        """Boolean mask of ``segment`` ("approach" or "retract")."""
        self._need("split")
        if segment not in ("approach", "retract"):
            raise ValueError(f"segment must be 'approach' or 'retract', got {segment!r}")
        return getattr(self, segment)

    def _need(self, stage: str):
        if stage not in self.done:
            raise FitError(
                f"{self.source}: this needs the {stage!r} stage, which has not run "
                f"(stages run: {', '.join(self.done) or 'none'})"
            )

    def evolve(self, stage: str, info=None, **changes) -> "PreparedCurve":
        """A copy with ``changes`` and ``stage`` appended to :attr:`done`."""
        new_info = dict(self.info)
        if info is not None:
            new_info[stage] = MappingProxyType(dict(info))
        return dataclasses.replace(self, done=self.done + (stage,), info=new_info, **changes)


# ----------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class Stage:
    """A registered preprocessing stage.

    Attributes
    ----------
    name : str
    function : callable(PreparedCurve, **options) -> PreparedCurve
    options : tuple of Option
    requires : tuple of str
        Stages that must come earlier in the pipeline.
    doc : str
    resolver : callable(dict) -> (dict, tuple of str), optional
        For stages whose options depend on one of them (``contact``): returns
        the full option set and the extra requirements.
    """

    name: str
    function: Callable[..., PreparedCurve]
    options: tuple[Option, ...] = ()
    requires: tuple[str, ...] = ()
    doc: str = ""
    resolver: Callable[[dict], tuple[dict, tuple[str, ...]]] | None = None

    def resolve(self, given: Mapping[str, Any] | None) -> tuple[dict, tuple[str, ...]]:
        if self.resolver is not None:
            return self.resolver(dict(given or {}))
        return resolve_options(self.options, given, f"stage {self.name!r}"), self.requires


#: Registered stages, by name, in their natural order.
STAGES: dict[str, Stage] = {}


def register_stage(stage: Stage) -> Stage:
    """Add ``stage`` to :data:`STAGES`."""
    if stage.name in STAGES:
        raise ValueError(f"stage {stage.name!r} registered twice")
    STAGES[stage.name] = stage
    return stage


def _parse_entry(entry, position: int) -> tuple[str, dict]:
    if isinstance(entry, StageSpec):
        return entry.name, dict(entry.options)
    if isinstance(entry, str):
        return entry, {}
    if isinstance(entry, Mapping):
        unknown = sorted(set(entry) - {"stage", "options"})
        if "stage" not in entry or unknown:
            raise ConfigError(
                f"pipeline entry {position + 1}: expected {{'stage': NAME, "
                f"'options': {{...}}}}, got {dict(entry)!r}"
            )
        opts = entry.get("options") or {}
        if not isinstance(opts, Mapping):
            raise ConfigError(
                f"pipeline entry {position + 1} ({entry['stage']!r}): 'options' "
                f"must be a mapping, got {opts!r}"
            )
        return str(entry["stage"]), dict(opts)
    raise ConfigError(
        f"pipeline entry {position + 1}: expected a stage name or a mapping, got {entry!r}"
    )


def validate_pipeline(pipeline: Sequence) -> tuple[StageSpec, ...]:
    """Check a pipeline and return it resolved (every option with its value).

    Raises
    ------
    ConfigError
        An unknown stage or option, an invalid value, a stage listed twice, or
        a stage placed before a stage it requires (the message names the stage
        and what it needs).
    """
    if isinstance(pipeline, (str, bytes)) or not isinstance(pipeline, Sequence):
        raise ConfigError(f"a pipeline is a list of stages, got {pipeline!r}")
    if not pipeline:
        raise ConfigError("the pipeline is empty; it needs at least the 'force' stage")
    resolved = []
    seen: list[str] = []
    for i, entry in enumerate(pipeline):
        name, given = _parse_entry(entry, i)
        if name not in STAGES:
            raise ConfigError(
                f"pipeline entry {i + 1}: unknown stage {name!r}; known stages: {', '.join(STAGES)}"
            )
        if name in seen:
            raise ConfigError(f"pipeline entry {i + 1}: stage {name!r} is listed twice")
        opts, requires = STAGES[name].resolve(given)
        missing = [r for r in requires if r not in seen]
        if missing:
            later = [
                r for r in missing if r in [_parse_entry(e, j)[0] for j, e in enumerate(pipeline)]
            ]
            how = (
                f"move {', '.join(map(repr, later))} before it"
                if later
                else f"add {', '.join(map(repr, missing))} before it"
            )
            raise ConfigError(
                f"pipeline entry {i + 1}: stage {name!r} requires "
                f"{', '.join(map(repr, missing))} to run earlier; {how}"
            )
        seen.append(name)
        resolved.append(StageSpec(name, opts))
    return tuple(resolved)


def canonical_json(stages: Sequence[StageSpec]) -> str:
    """The canonical JSON text of a resolved pipeline (sorted keys, no spaces)."""
    doc = {"schema": PIPELINE_SCHEMA_VERSION, "stages": [s.to_dict() for s in stages]}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


def pipeline_hash(pipeline: Sequence) -> str:
    """sha256 (hex) of the canonical JSON of the resolved pipeline."""
    stages = pipeline if all(isinstance(s, StageSpec) for s in pipeline) else None
    if stages is None:
        stages = validate_pipeline(pipeline)
    return hashlib.sha256(canonical_json(stages).encode()).hexdigest()


def run_pipeline(curve: ForceCurve, pipeline: Sequence | None = None) -> PreparedCurve:
    """Validate ``pipeline`` (default :data:`DEFAULT_PIPELINE`), then run it on ``curve``."""
    stages = validate_pipeline(DEFAULT_PIPELINE if pipeline is None else pipeline)
    h = pipeline_hash(stages)
    prep = PreparedCurve(
        curve=curve, height=_choose_height(curve, "auto"), stages=stages, pipeline_hash=h
    )
    for spec in stages:
        prep = STAGES[spec.name].function(prep, **spec.options)
    return prep


# ----------------------------------------------------------------------------- force
def _choose_height(curve: ForceCurve, which: str) -> np.ndarray:
    if which == "auto":
        which = "measured" if curve.height_measured is not None else "piezo"
    h = curve.columns.get(f"height_{which}")
    if h is None:
        raise ConfigError(
            f"{curve.metadata.get('path', '?')}: stage 'force': the curve has no "
            f"height_{which} column; use height 'auto' or 'piezo'"
        )
    return h


def _stage_force(prep: PreparedCurve, spring_constant, sensitivity, height) -> PreparedCurve:
    c = prep.curve
    meta = c.metadata
    k_file = meta.get("spring_constant")
    k = spring_constant if spring_constant is not None else k_file
    if k is None:
        raise MissingMetadataError(
            ["spring_constant"],
            meta.get("path"),
            hint="give it to the loader (spring_constant=...) or as the "
            "'force' stage option spring_constant [N/m]",
        )
    factor = 1.0
    if sensitivity is not None:
        s_file = meta.get("sensitivity")
        if s_file is None:
            raise MissingMetadataError(
                ["sensitivity"],
                meta.get("path"),
                hint="a sensitivity recalibration needs the sensitivity the loader used; "
                "reload with ehd_pipeline.load(path, sensitivity=S) instead",
            )
        factor = sensitivity / s_file
    if "deflection" in c.columns:
        force = c.columns["deflection"] * factor * k
    else:
        stored = c.columns["force"]
        if k_file is not None:
            force = stored * factor * (k / k_file)
        elif factor != 1.0 or spring_constant is not None:
            # force given directly by the file, no spring constant: only k for deflection
            force = stored * factor
        else:
            force = stored
    return prep.evolve(
        "force",
        {"spring_constant": k, "sensitivity_factor": factor},
        force=force,
        spring_constant=float(k),
        height=_choose_height(c, height),
    )


register_stage(
    Stage(
        "force",
        _stage_force,
        (
            Option(
                "spring_constant",
                None,
                "N/m",
                "override of the file's spring constant",
                exclusive_minimum=True,
                minimum=0.0,
                allow_none=True,
            ),
            Option(
                "sensitivity",
                None,
                "m/V",
                "recalibrated deflection sensitivity",
                exclusive_minimum=True,
                minimum=0.0,
                allow_none=True,
            ),
            Option(
                "height",
                "auto",
                "",
                "base height: measured z sensor (auto: when present) or piezo",
                kind="str",
                choices=("auto", "measured", "piezo"),
            ),
        ),
        doc="deflection -> force",
    )
)


# ----------------------------------------------------------------------------- split
def _running_mean(x, n):
    if n <= 1 or x.size < n:
        return x
    kernel = np.ones(n) / n
    pad = n // 2
    xp = np.pad(x, (pad, n - 1 - pad), mode="edge")
    return np.convolve(xp, kernel, mode="valid")


def _stage_split(prep: PreparedCurve, method, smooth) -> PreparedCurve:
    seg = prep.curve.segment
    has_both = bool(np.any(seg == 0) and np.any(seg == 1))
    if method == "auto":
        method = "segments" if has_both else "turning_point"
    n = seg.size
    if method == "segments":
        approach = seg == 0
        retract = seg == 1
        if not approach.any():
            raise FitError(
                f"{prep.source}: stage 'split': no point has segment code 0 "
                f"(approach); use method 'turning_point'"
            )
        info = {"method": "segments"}
    else:
        hs = _running_mean(np.asarray(prep.height, float), smooth)
        turn = int(np.argmin(hs))
        idx = np.arange(n)
        approach = idx <= turn
        retract = idx > turn
        info = {"method": "turning_point", "turning_index": turn}
    if np.count_nonzero(approach) < 2:
        raise FitError(f"{prep.source}: stage 'split': the approach has fewer than 2 points")
    return prep.evolve("split", info, approach=approach, retract=retract)


register_stage(
    Stage(
        "split",
        _stage_split,
        (
            Option(
                "method",
                "auto",
                "",
                "segment codes (auto: when the file has approach and retract "
                "codes) or the turning point of the base height",
                kind="str",
                choices=("auto", "segments", "turning_point"),
            ),
            Option(
                "smooth",
                9,
                "",
                "running-mean width [points] before locating the turning point",
                kind="int",
                minimum=1,
            ),
        ),
        requires=("force",),
        doc="approach / retract split",
    )
)


# ----------------------------------------------------------------------------- baseline
def _difference_sigma(r):
    """Noise from successive differences: 1.4826 MAD(diff r)/sqrt(2), blind to smooth trends."""
    if r.size < 3:
        return _robust_sigma(r)
    d = np.diff(r)
    s = 1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0)
    return float(s) if s > 0 else _robust_sigma(r)


def _robust_sigma(r):
    med = np.median(r)
    s = 1.4826 * np.median(np.abs(r - med))
    if not s > 0:
        s = float(np.std(r))
    return float(s)


@dataclass(frozen=True)
class _LineFit:
    """One segment's far-field line: offset [N] at href, slope [N/m], white noise [N],
    points kept, base speed [m/s] or None, robust scatter [N]."""

    offset: float
    slope: float
    noise: float
    n_points: int
    speed: float | None
    scatter: float


def _fit_baseline(h, f, t, degree, href, robust) -> _LineFit:
    keep = np.ones(h.size, bool)
    for _ in range(5 if robust else 1):
        x = h[keep] - href
        if degree == 1 and np.ptp(x) > 0:
            slope, offset = np.polyfit(x, f[keep], 1)
        else:
            slope, offset = 0.0, float(np.mean(f[keep]))
        res = f - (offset + slope * (h - href))
        sigma = _robust_sigma(res[keep])
        new = np.abs(res) <= 4.0 * sigma if sigma > 0 else keep
        if np.count_nonzero(new) < max(5, degree + 3) or np.array_equal(new, keep):
            break
        keep = new
    scatter = _robust_sigma(res[keep])
    sigma = _difference_sigma(res[keep])
    speed = None
    if t is not None and np.ptp(t[keep]) > 0:
        speed = float(abs(np.polyfit(t[keep], h[keep], 1)[0]))
    return _LineFit(float(offset), float(slope), sigma, int(np.count_nonzero(keep)), speed, scatter)


def _common_tilt(h, f, sels, href, robust):
    """One slope shared by the segments, one offset each: f = o_s + slope (h - href)."""
    rows = [np.flatnonzero(sel) for sel in sels]
    idx = np.concatenate(rows)
    A = np.zeros((idx.size, len(rows) + 1))
    start = 0
    for j, r in enumerate(rows):
        A[start : start + r.size, j] = 1.0
        start += r.size
    A[:, -1] = h[idx] - href
    y = f[idx]
    keep = np.ones(idx.size, bool)
    for _ in range(5 if robust else 1):
        coef, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
        res = y - A @ coef
        sigma = _robust_sigma(res[keep])
        new = np.abs(res) <= 4.0 * sigma if sigma > 0 else keep
        if np.count_nonzero(new) < len(rows) + 4 or np.array_equal(new, keep):
            break
        keep = new
    return float(coef[-1])


def _stage_baseline(
    prep: PreparedCurve, region, fraction, degree, tilt, drag, robust
) -> PreparedCurve:
    h = np.asarray(prep.height, float)
    f = np.asarray(prep.force, float)
    t = _time_or_none(prep)
    if t is None:  # no time base: the baseline without the drag speeds
        t = np.zeros(h.size)
    segments = {}
    for name in ("approach", "retract"):
        m = prep.mask(name)
        if np.count_nonzero(m) == 0:
            continue
        hs = h[m]
        if region is None:
            lo = hs.max() - fraction * np.ptp(hs)
            hi = hs.max()
        else:
            lo, hi = region
        sel = m & (h >= lo) & (h <= hi)
        if np.count_nonzero(sel) < 5:
            if name == "retract" and region is None and np.count_nonzero(m) < 5:
                continue
            raise FitError(
                f"{prep.source}: stage 'baseline': only {np.count_nonzero(sel)} "
                f"{name} points in the baseline region [{lo:.6g}, {hi:.6g}] m of "
                f"height; widen 'region' or 'fraction'"
            )
        segments[name] = (sel, (float(lo), float(hi)))
    if "approach" not in segments:
        raise FitError(f"{prep.source}: stage 'baseline': no approach points to fit")
    union = np.zeros(h.size, bool)
    for sel, _ in segments.values():
        union |= sel
    href = float(np.mean(h[union]))
    fits = {}
    common = None
    if degree == 1 and tilt == "common" and len(segments) > 1:
        common = _common_tilt(h, f, [sel for sel, _ in segments.values()], href, robust)
    for name, (sel, reg) in segments.items():
        tt = t[sel] if np.ptp(t) > 0 else None
        if common is None:
            line = _fit_baseline(h[sel], f[sel], tt, degree, href, robust)
            slope = line.slope
        else:
            line = _fit_baseline(h[sel], f[sel] - common * (h[sel] - href), tt, 0, href, robust)
            slope = common
        off, sigma, npts, speed, scatter = (
            line.offset,
            line.noise,
            line.n_points,
            line.speed,
            line.scatter,
        )
        if speed is None:
            speed = prep.curve.metadata.get(f"speed_{name}")
        if not sigma > 0:
            raise FitError(
                f"{prep.source}: stage 'baseline': the {name} baseline has zero noise "
                "(constant force); the data cannot be weighted"
            )
        fits[name] = BaselineFit(name, off, slope, href, reg, sigma, npts, speed, scatter)
    a = fits["approach"]
    r = fits.get("retract")
    coef = drag_a = drag_r = None
    if r is not None and a.speed and r.speed:
        coef = (a.offset - r.offset) / (a.speed + r.speed)
        zero = a.offset - coef * a.speed
        drag_a, drag_r = coef * a.speed, -coef * r.speed
    else:
        zero = a.offset
    corr = np.empty_like(f)
    other = np.ones(h.size, bool)
    for name, fit in fits.items():
        m = prep.mask(name)
        other &= ~m
        off = fit.offset if (drag == "subtract" or coef is None) else zero
        corr[m] = off + fit.slope * (h[m] - href)
    corr[other] = zero + a.slope * (h[other] - href)
    result = BaselineResult(MappingProxyType(fits), float(zero), drag, coef, drag_a, drag_r)
    return prep.evolve("baseline", {"reference_height": href}, force=f - corr, baseline=result)


register_stage(
    Stage(
        "baseline",
        _stage_baseline,
        (
            Option(
                "region",
                None,
                "m",
                "base-height range [low, high] of the far field (default: "
                "automatic, see 'fraction')",
                kind="range",
                allow_none=True,
            ),
            Option(
                "fraction",
                0.3,
                "",
                "automatic region: this fraction of each segment's height "
                "range farthest from the sample",
                exclusive_minimum=True,
                minimum=0.0,
                maximum=1.0,
            ),
            Option(
                "degree",
                1,
                "",
                "0: offset only; 1: offset and tilt",
                kind="int",
                minimum=0,
                maximum=1,
            ),
            Option(
                "tilt",
                "separate",
                "",
                "tilt fitted per segment, or one tilt common to approach "
                "and retract (keeps the antisymmetric far-field drainage tail in the data)",
                kind="str",
                choices=("separate", "common"),
            ),
            Option(
                "drag",
                "keep",
                "",
                "keep the velocity-dependent drag offset in the force (and "
                "report it) or subtract it",
                kind="str",
                choices=("keep", "subtract"),
            ),
            Option("robust", True, "", "iterative 4-sigma clipping of outliers", kind="bool"),
        ),
        requires=("force", "split"),
        doc="far-field offset and tilt, per segment; cantilever drag reported",
    )
)


# ----------------------------------------------------------------------------- velocity
def _runs(mask):
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def _derivative(y, t, window, polyorder):
    n = y.size
    if n < 3:
        return np.zeros(n) if n < 2 else np.gradient(y, t)
    w = min(window, n if n % 2 else n - 1)
    dt = np.diff(t)
    uniform = np.all(dt > 0) and np.ptp(dt) <= 1e-3 * np.median(dt)
    if w <= polyorder:
        return np.gradient(y, t)
    if uniform:
        return savgol_filter(y, w, polyorder, deriv=1, delta=float(np.mean(dt)), mode="interp")
    return np.gradient(savgol_filter(y, w, polyorder, mode="interp"), t)


def _time_or_none(prep) -> np.ndarray | None:
    """The curve's time [s], or None when it has no time base (no time column, no rate)."""
    try:
        return np.asarray(prep.time, float)
    except MissingMetadataError as exc:
        if "rate" in exc.keys:
            return None
        raise


def _stage_velocity(prep: PreparedCurve, window, polyorder) -> PreparedCurve:
    if polyorder >= window:
        raise ConfigError(
            f"stage 'velocity': 'polyorder' ({polyorder}) must be smaller than 'window' ({window})"
        )
    t = _time_or_none(prep)
    if t is None:
        # a file without a time base (no time column, no rate): no velocities; the fits
        # that need them (drainage, EHD) say so, an indentation fit does not need them
        return prep.evolve("velocity", {"window": window, "polyorder": polyorder, "time": None})
    if not np.ptp(t) > 0:
        raise FitError(
            f"{prep.source}: stage 'velocity': the time column is constant; "
            "velocities need a time base"
        )
    tip = np.asarray(prep.tip_position, float)
    h = np.asarray(prep.height, float)
    v = np.zeros_like(tip)
    vp = np.zeros_like(tip)
    covered = np.zeros(tip.size, bool)
    for m in (prep.approach, prep.retract, ~(prep.approach | prep.retract)):
        for run in _runs(m):
            tr = t[run]
            if np.ptp(tr) == 0:
                continue
            v[run] = _derivative(tip[run], tr, window, polyorder)
            vp[run] = _derivative(h[run], tr, window, polyorder)
            covered[run] = True
    return prep.evolve(
        "velocity", {"window": window, "polyorder": polyorder}, velocity=v, piezo_velocity=vp
    )


register_stage(
    Stage(
        "velocity",
        _stage_velocity,
        (
            Option("window", 7, "", "Savitzky-Golay window [points, odd]", kind="int", minimum=3),
            Option(
                "polyorder",
                3,
                "",
                "Savitzky-Golay polynomial degree (3: exact for a cubic, so "
                "the deceleration next to the wall does not bias dD/dt)",
                kind="int",
                minimum=1,
                maximum=5,
            ),
        ),
        requires=("force", "split", "baseline"),
        doc="sphere velocity dD/dt and base velocity dh/dt",
    )
)


# ----------------------------------------------------------------------------- contact
_CONTACT_OPTIONS = (
    Option(
        "method",
        _contact.DEFAULT_METHOD,
        "",
        "contact method (ehd_pipeline.analysis.contact)",
        kind="str",
    ),
    Option(
        "segment", "approach", "", "segment searched", kind="str", choices=("approach", "retract")
    ),
)


def _resolve_contact(given: dict):
    own = {o.name for o in _CONTACT_OPTIONS}
    mine = {k: v for k, v in given.items() if k in own}
    rest = {k: v for k, v in given.items() if k not in own}
    opts = resolve_options(_CONTACT_OPTIONS, mine, "stage 'contact'")
    try:
        method = _contact.get_contact_method(opts["method"])
        method_opts = _contact.resolve_method_options(opts["method"], rest)
    except ConfigError as exc:
        raise ConfigError(f"stage 'contact': {exc}") from None
    opts.update(method_opts)
    return opts, ("force", "split", "baseline") + tuple(method.requires)


def contact_input(prep: PreparedCurve, segment: str = "approach") -> _contact.ContactInput:
    """The :class:`~ehd_pipeline.analysis.contact.ContactInput` of one segment of ``prep``."""
    for st in ("force", "split", "baseline"):
        prep._need(st)
    m = prep.mask(segment)
    if np.count_nonzero(m) == 0:
        raise FitError(f"{prep.source}: stage 'contact': the curve has no {segment} segment")
    v = None if prep.velocity is None else prep.velocity[m]
    vp = None if prep.piezo_velocity is None else prep.piezo_velocity[m]
    kept = prep.baseline.kept_offset(segment)
    return _contact.ContactInput(
        height=prep.height[m],
        force=prep.force[m] - kept,
        tip_position=prep.tip_position[m],
        # no time base: NaN times (no contact method reads them; velocities are None)
        time=t[m]
        if (t := _time_or_none(prep)) is not None
        else np.full(np.count_nonzero(m), np.nan),
        noise=prep.baseline.scatter(segment),
        deflection_offset=kept / prep.spring_constant,
        spring_constant=prep.spring_constant,
        velocity=v,
        piezo_velocity=vp,
        probe_radius=prep.curve.metadata.get("probe_radius"),
        segment=segment,
        source=prep.source,
    )


def _stage_contact(prep: PreparedCurve, method, segment, **method_options) -> PreparedCurve:
    data = contact_input(prep, segment)
    est = _contact.find_contact(data, method, method_options)
    global_index = int(np.flatnonzero(prep.mask(segment))[est.index])
    return prep.evolve("contact", {"global_index": global_index}, contact=est)


register_stage(
    Stage(
        "contact",
        _stage_contact,
        _CONTACT_OPTIONS,
        ("force", "split", "baseline"),
        doc="contact point (tip position at contact)",
        resolver=_resolve_contact,
    )
)


# ----------------------------------------------------------------------------- separation
def _stage_separation(prep: PreparedCurve) -> PreparedCurve:
    sep = prep.tip_position - prep.contact.position
    return prep.evolve("separation", {"contact_position": prep.contact.position}, separation=sep)


register_stage(
    Stage(
        "separation",
        _stage_separation,
        (),
        ("contact",),
        doc="separation D = tip position - tip position at contact",
    )
)

#: The default pipeline (every stage with its defaults).
DEFAULT_PIPELINE = ("force", "split", "baseline", "velocity", "contact", "separation")
