"""The one exception hierarchy of ehd_pipeline.

Every error the package raises on purpose derives from :class:`EhdError`
and, where it makes sense, from a builtin as well, so that callers may catch
either ``EhdError`` (everything of ours) or the builtin they already know
(``ValueError``, ``KeyError``, ...).

Messages name the file (where there is one), the field and the fix.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "EhdError",
    "FormatError",
    "UnknownFormatError",
    "MissingMetadataError",
    "SceneError",
    "ConfigError",
    "SolverError",
    "FitError",
    "ParameterError",
    "ResultsFileError",
    "CalibrationError",
    "FringeError",
    "EhdWarning",
    "PlausibilityWarning",
    "ContactWarning",
]


class EhdError(Exception):
    """Base class of every error raised by ehd_pipeline."""


class FormatError(ValueError, EhdError):
    """A file could not be read: wrong content, truncated, corrupt, bad values."""

    def __init__(self, message: str, path=None):
        self.path = None if path is None else str(path)
        if path is not None and str(path) not in message:
            message = f"{path}: {message}"
        super().__init__(message)


class UnknownFormatError(FormatError):
    """No registered loader recognises the file (by suffix or by content)."""


class MissingMetadataError(KeyError, EhdError):
    """Metadata needed to convert a file to SI units is absent.

    Attributes
    ----------
    keys : tuple of str
        All the missing metadata keys (named at once, not one at a time).
    path : str or None
        The file that lacks them.
    """

    def __init__(self, keys: Iterable[str], path=None, hint: str | None = None):
        self.keys = tuple(keys)
        self.path = None if path is None else str(path)
        names = ", ".join(repr(k) for k in self.keys)
        where = f"{self.path}: " if self.path else ""
        msg = f"{where}missing metadata {names}"
        if hint is None:
            kw = ", ".join(f"{k.replace(' ', '_')}=..." for k in self.keys)
            hint = (
                f"supply it as a keyword override, e.g. ehd_pipeline.load(path, {kw}), "
                "on the command line (ehd ... --spring-constant K --sensitivity S), "
                "or in the experiment's experiment.yaml under 'metadata'"
            )
        self.message = f"{msg}; {hint}"
        super().__init__(self.message)

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return self.message


class SceneError(ValueError, EhdError):
    """A scene (solver input) is invalid: unknown key, missing key, impossible value."""


class ConfigError(ValueError, EhdError):
    """A configuration file (workflow config, experiment.yaml) is invalid."""


class SolverError(RuntimeError, EhdError):
    """The solver could not proceed (raised only where a result object cannot say it)."""


class FitError(RuntimeError, EhdError):
    """A fit could not be set up (missing parameters, bad data)."""


class ParameterError(ValueError, EhdError):
    """A physics or kernel function got an impossible argument (negative length, bad model name)."""


class ResultsFileError(FormatError):
    """An HDF5 results file does not follow the documented schema."""


class CalibrationError(ValueError, EhdError):
    """A wavelength calibration could not be made or is unusable (too few lines, bad fit)."""


class FringeError(ValueError, EhdError):
    """FECO fringes could not be traced or assigned an order unambiguously."""


class EhdWarning(UserWarning):
    """Base class of every warning issued by ehd_pipeline."""


class PlausibilityWarning(EhdWarning):
    """A value read or given is possible but implausible (a likely unit slip, a cut recording).

    Also issued at load time by :mod:`ehd_pipeline.io._plausibility` when the
    data disagree with what the file itself records, or with physics (a force
    rise far above the recorded trigger set-point, a contact compliance far
    above 1); those texts are kept in the curve's
    ``metadata["extra"]["plausibility_warnings"]``.
    """


class ContactWarning(EhdWarning):
    """A contact point was found but is doubtful: definitions disagree, or the method's
    assumption (a hard wall) does not hold for this curve."""
