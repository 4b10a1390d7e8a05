"""Registry of file formats and the dispatching :func:`load`.

Each format module in :mod:`ehd_pipeline.io` ends with one
:class:`FormatDescription` named ``FORMAT``; the modules are registered from
the explicit list :data:`FORMAT_MODULES` below (add a line to add a format).
Dispatch: first by suffix (when several formats share a suffix, their
``detect`` decides), then, for an unknown suffix, by content sniffing with
every format's ``detect``.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from .. import _calibration
from ..errors import EhdError, FormatError, PlausibilityWarning, UnknownFormatError

__all__ = ["FormatDescription", "FORMAT_MODULES", "formats", "find_format", "load", "iter_curves"]

#: Modules (relative to ``ehd_pipeline.io``, or a full name) that each define ``FORMAT``.
FORMAT_MODULES = (
    "results",  # before the other .h5 formats: its detect checks the schema attribute
    "bruker",
    # formats with a signature header first: on a shared suffix (.csv, .txt, .zip) they
    # are sniffed before the generic text formats, so their files are found with one read
    "afm_workshop",
    "afm_workshop_map",
    "chiaro",
    "dynamic_csv",
    "text",
    "sfa_csv",
    "sfa_hdf5",
    "jpk",
    "igor",
    "ntmdt",
    "afmformats_hdf5",
    "afmformats_tab",
    "ehd_pipeline.feco._format",  # FECO stacks: pixels in io.feco_stack, tracing in feco
)


@dataclass(frozen=True)
class FormatDescription:
    """What the registry needs to know of one file format.

    Parameters
    ----------
    name : str
        Short unique name, e.g. ``"jpk-force"``.
    label : str
        Human-readable description.
    suffixes : tuple of str
        Lower-case suffixes including the dot, e.g. ``(".jpk-force",)``.
    detect : callable(path) -> bool
        Cheap content check (reads at most a few kB); must not raise.
    loader : callable(path, **overrides) -> list
        Reads the file and returns a list of measurements
        (:class:`~ehd_pipeline.data.ForceCurve` or
        :class:`~ehd_pipeline.data.FilmProfiles`).
    kind : {"afm", "sfa", "dynamic"}
        What the loader yields: force curves, film profiles or a dynamic
        (oscillatory) response.
    iterate : callable(path, **overrides) -> iterator, optional
        Yields the file's measurements one at a time, each equal to the
        loader's (maps: one curve read per step, so a map need not be held
        at once); :func:`iter_curves` uses it. None: the loader's list.
    """

    name: str
    label: str
    suffixes: tuple[str, ...]
    detect: Callable[[Path], bool]
    loader: Callable[..., list]
    kind: str = "afm"
    iterate: Callable[..., Iterator] | None = None

    def __post_init__(self):
        if not self.name or not isinstance(self.name, str):
            raise ValueError("format name must be a non-empty string")
        if not self.suffixes or any(not s.startswith(".") or s != s.lower() for s in self.suffixes):
            raise ValueError(
                f"format {self.name!r}: suffixes must be lower-case and start with '.'"
            )
        if not callable(self.detect) or not callable(self.loader):
            raise ValueError(f"format {self.name!r}: detect and loader must be callable")
        if self.kind not in ("afm", "sfa", "dynamic"):
            raise ValueError(f"format {self.name!r}: kind must be 'afm', 'sfa' or 'dynamic'")


_FORMATS: dict[str, FormatDescription] | None = None


def formats() -> dict[str, FormatDescription]:
    """All registered formats, by name (imported on first use)."""
    global _FORMATS
    if _FORMATS is None:
        found = {}
        for modname in FORMAT_MODULES:
            full = modname if modname.startswith("ehd_pipeline.") else f"ehd_pipeline.io.{modname}"
            mod = importlib.import_module(full)
            desc = mod.FORMAT
            if not isinstance(desc, FormatDescription):
                raise TypeError(f"{full}.FORMAT is not a FormatDescription")
            if desc.name in found:
                raise ValueError(f"format name {desc.name!r} registered twice")
            found[desc.name] = desc
        _FORMATS = found
    return _FORMATS


def _suffix(path: Path) -> str:
    name = path.name.lower()
    # longest registered suffix that matches ('.jpk-force-map' before '.map')
    matches = [s for f in formats().values() for s in f.suffixes if name.endswith(s)]
    return max(matches, key=len) if matches else path.suffix.lower()


def _safe_detect(fmt: FormatDescription, path: Path) -> bool:
    try:
        return bool(fmt.detect(path))
    except Exception:  # a detector must never decide by crashing
        return False


def find_format(path) -> FormatDescription:
    """The format of ``path``: by suffix, then by content.

    Raises
    ------
    UnknownFormatError
        No registered format recognises the file.
    FormatError
        The file does not exist, is not a regular file or is empty.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError("file not found; check the path", path)
    if not path.is_file():
        raise FormatError("not a regular file", path)
    if path.stat().st_size == 0:
        raise FormatError("the file is empty (0 bytes)", path)
    suffix = _suffix(path)
    candidates = [f for f in formats().values() if suffix in f.suffixes]
    if len(candidates) == 1:
        return candidates[0]
    if len(candidates) > 1:
        for f in candidates:
            if _safe_detect(f, path):
                return f
        names = ", ".join(f.name for f in candidates)
        raise UnknownFormatError(
            f"suffix {suffix!r} is shared by formats {names}, and the content matches none of them",
            path,
        )
    for f in formats().values():
        if _safe_detect(f, path):
            return f
    known = sorted({s for f in formats().values() for s in f.suffixes})
    raise UnknownFormatError(
        f"unknown file format (suffix {suffix!r}, content not recognised); "
        f"known suffixes: {' '.join(known)}",
        path,
    )


def load(path, **metadata_overrides) -> list:
    """Load every measurement in an instrument file, in SI units.

    Parameters
    ----------
    path : str or Path
        The file.
    **metadata_overrides
        Metadata in SI units that replaces or supplies values of the file,
        e.g. ``spring_constant=0.05`` [N/m], ``sensitivity=50e-9`` [m/V].

    Returns
    -------
    list of ForceCurve or FilmProfiles
        One entry per curve (maps and QI files hold several).

    Raises
    ------
    FormatError, MissingMetadataError (both :class:`~ehd_pipeline.errors.EhdError`)
        The file cannot be read, or metadata needed for SI units is absent.

    Warns
    -----
    PlausibilityWarning
        Once per file and check when curves disagree with what the file
        records (see :mod:`ehd_pipeline.io._plausibility`); the texts are
        also kept in each curve's ``metadata["extra"]["plausibility_warnings"]``.
    """
    from ._archive import check_zip_bounds

    path = Path(path)
    check_zip_bounds(path)  # zip members bounded before any detector or loader inflates them
    fmt = find_format(path)
    unit = _SENSITIVITY_UNITS.get(fmt.name)
    notes = _check_overrides(metadata_overrides, path, unit)
    with _reader_errors(fmt, path):
        items = fmt.loader(path, **metadata_overrides)
        items = _flag_implausible(items, metadata_overrides, notes, path, unit)
    from ._plausibility import warn_file

    warn_file(path, items)
    return items


class _reader_errors:
    """Context of a format's reader: its failures become :class:`FormatError` naming the
    file (an :class:`EhdError` and interrupts pass unchanged; afmformats' errors derive
    from BaseException)."""

    def __init__(self, fmt, path):
        self.fmt, self.path = fmt, path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is None or isinstance(exc, (EhdError, KeyboardInterrupt, SystemExit, GeneratorExit)):
            return False
        if isinstance(exc, MemoryError):
            raise FormatError(
                f"{self.fmt.label}: the file claims more data than fits in memory "
                "(corrupt header?)",
                self.path,
            ) from None
        raise FormatError(
            f"{self.fmt.label}: cannot read the file ({type(exc).__name__}: {exc})", self.path
        ) from exc


_END = object()  # the end of a reader's iteration


def iter_curves(path, **metadata_overrides) -> Iterator:
    """The measurements of an instrument file one at a time (SI units), as :func:`load`.

    For formats with an ``iterate`` reader (force maps, QI maps, force
    volumes: JPK, Bruker) one curve is read per step, so a map of any size
    is never held at once; other formats (the AFM Workshop zip map among
    them) fall back to :func:`load` and yield from its list. Each item holds
    :func:`load`'s columns for the same index and its metadata (grid, calibration,
    per-curve plausibility findings); JPK files are read by our own reader
    (:mod:`ehd_pipeline.io._jpk_direct`, equal to afmformats' values to
    1e-12), so descriptive ``extra`` entries only afmformats reports (session
    id, feedback mode, ...) and ``speed_retract`` are absent. The whole-file
    check of the grid positions (:func:`~ehd_pipeline.io._plausibility.check_positions`,
    which needs every curve) is not made. Each warning text is issued once per
    file; the per-check :class:`PlausibilityWarning` summary when the iteration ends.

    Raises
    ------
    FormatError, MissingMetadataError
        As :func:`load`, when the iteration starts or at the curve that fails.
    """
    from ._archive import check_zip_bounds
    from ._plausibility import EXTRA_KEY, warn_file

    path = Path(path)
    check_zip_bounds(path)
    fmt = find_format(path)
    if fmt.iterate is None:
        yield from load(path, **metadata_overrides)
        return
    unit = _SENSITIVITY_UNITS.get(fmt.name)
    notes = _check_overrides(metadata_overrides, path, unit)
    seen, texts = [], {}  # each curve's findings (for the summary at the end); warning texts
    items = iter(fmt.iterate(path, **metadata_overrides))
    while True:
        # warnings are caught around the read only, never while the consumer holds the item
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with _reader_errors(fmt, path):
                item = next(items, _END)
            if item is _END:
                break
            (item,) = _flag_implausible([item], metadata_overrides, notes, path, unit)
        for w in caught:
            if str(w.message) not in texts:
                texts[str(w.message)] = w.category
                if not issubclass(w.category, PlausibilityWarning):
                    warnings.warn(w.message, w.category, stacklevel=2)
        found = (item.metadata.get("extra") or {}).get(EXTRA_KEY)
        seen.append(_MetaOnly({"extra": {EXTRA_KEY: found}} if found else {}))
        yield item
    for text, category in texts.items():  # once per file, not once per curve
        if issubclass(category, PlausibilityWarning):
            warnings.warn(text, category, stacklevel=2)
    warn_file(path, seen)


@dataclass(frozen=True)
class _MetaOnly:
    metadata: dict


#: Formats whose ``sensitivity`` is not in m/V (NT-MDT: metres per ampere of DFL signal).
_SENSITIVITY_UNITS = {"ntmdt-txt": "m/A"}


def _check_overrides(overrides: dict, path: Path, unit) -> list[str]:
    """Refuse impossible calibration overrides; the warning texts of implausible ones."""
    notes = []
    for key, value in overrides.items():
        if key in _calibration.KEYS and value is not None:
            u = unit if key == "sensitivity" else None
            _calibration.check_calibration(key, value, path=path, source="override", unit=u)
            note = _calibration.implausibility(key, value, source="override", unit=u)
            if note:
                notes.append(note)
    return notes


def _flag_implausible(items: list, overrides: dict, notes: list[str], path: Path, unit) -> list:
    """Warn (:class:`PlausibilityWarning`) about implausible calibrations, and record them.

    Checks the overrides and the values the file itself states (every key of
    :data:`ehd_pipeline._calibration.BOUNDS` a curve's metadata holds that
    no override replaced); the texts are added, as ``"calibration: ..."``
    findings, to each affected curve's ``metadata["extra"]["plausibility_warnings"]``
    (the one list of load-time warnings) and issued once per load.
    """
    from ._plausibility import Finding, flag

    out = []
    seen = dict.fromkeys(notes)
    for item in items:
        meta = getattr(item, "metadata", None)
        if meta is None:
            out.append(item)
            continue
        mine = list(notes)
        for key in _calibration.KEYS:
            if key in meta and overrides.get(key) is None:
                note = _calibration.implausibility(
                    key, meta[key], field=key, unit=unit if key == "sensitivity" else None
                )
                if note:
                    mine.append(note)
        if mine and hasattr(item, "with_metadata"):
            extra = dict(meta.get("extra") or {})
            for m in mine:
                flag(extra, Finding("calibration", m))
            item = item.with_metadata(extra=extra)
            seen.update(dict.fromkeys(mine))
        out.append(item)
    for note in seen:
        warnings.warn(f"{path}: {note}", PlausibilityWarning, stacklevel=3)
    return out
