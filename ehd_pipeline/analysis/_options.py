"""Option tables shared by the preprocessing stages and the contact methods.

An :class:`Option` names one user-settable value with its default, SI unit,
allowed values and a one-line description; :func:`resolve_options` checks a
user mapping against a table and returns the full, coerced option set (so the
resolved set, defaults included, can be hashed and stored with the results).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["Option", "resolve_options"]

_KINDS = ("float", "int", "str", "bool", "range")


@dataclass(frozen=True)
class Option:
    """One option of a stage or contact method.

    Parameters
    ----------
    name : str
        Option name (snake_case).
    default : object
        Default value (``None`` allowed when ``allow_none``); must itself be valid.
    unit : str
        SI unit of the value ("" for dimensionless or text).
    doc : str
        One-line description.
    kind : {"float", "int", "str", "bool", "range"}
        Value type; ``"range"`` is a pair ``[low, high]`` of floats with low < high.
    choices : tuple, optional
        Allowed values (for ``kind="str"``).
    minimum, maximum : float, optional
        Inclusive bounds (numbers) or bounds of both ends (ranges).
    exclusive_minimum : bool
        If true, the value must be strictly greater than ``minimum``.
    allow_none : bool
        ``None`` is a valid value (meaning "automatic" / "from the file").
    """

    name: str
    default: Any
    unit: str = ""
    doc: str = ""
    kind: str = "float"
    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    allow_none: bool = False

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"option {self.name!r}: kind must be one of {_KINDS}")

    def describe(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        extra = f"; one of {', '.join(map(str, self.choices))}" if self.choices else ""
        return f"{self.name}{unit} = {self.default!r}: {self.doc}{extra}"

    def validate(self, value, owner: str):
        """Coerce and check ``value``; raise :class:`ConfigError` naming ``owner``."""
        where = f"{owner}: option {self.name!r}"
        if value is None:
            if self.allow_none:
                return None
            raise ConfigError(f"{where} may not be null (default {self.default!r})")
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{where} must be true or false, got {value!r}")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{where} must be a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ConfigError(
                    f"{where} must be one of {', '.join(map(repr, self.choices))}, got {value!r}"
                )
            return value
        if self.kind == "range":
            if (
                isinstance(value, (str, bytes))
                or not isinstance(value, Sequence)
                or len(value) != 2
            ):
                raise ConfigError(
                    f"{where} must be a pair [low, high] [{self.unit}], got {value!r}"
                )
            lo, hi = (self._number(v, where) for v in value)
            if not lo < hi:
                raise ConfigError(f"{where} needs low < high, got [{lo!r}, {hi!r}]")
            for v in (lo, hi):
                self._bounds(v, where)
            return [lo, hi]
        number = self._number(value, where)
        if self.kind == "int":
            if isinstance(value, bool) or number != int(number):
                raise ConfigError(f"{where} must be an integer, got {value!r}")
            number = int(number)
        self._bounds(number, where)
        return number

    def _number(self, value, where):
        if isinstance(value, bool):
            raise ConfigError(f"{where} must be a number [{self.unit}], got {value!r}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where} must be a number [{self.unit}], got {value!r}") from None
        if not math.isfinite(number):
            raise ConfigError(f"{where} must be finite, got {value!r}")
        return number

    def _bounds(self, v, where):
        unit = f" {self.unit}" if self.unit else ""
        if self.minimum is not None:
            if self.exclusive_minimum and not v > self.minimum:
                raise ConfigError(f"{where} must be > {self.minimum}{unit}, got {v!r}")
            if v < self.minimum:
                raise ConfigError(f"{where} must be >= {self.minimum}{unit}, got {v!r}")
        if self.maximum is not None and v > self.maximum:
            raise ConfigError(f"{where} must be <= {self.maximum}{unit}, got {v!r}")


def resolve_options(
    table: Sequence[Option], given: Mapping[str, Any] | None, owner: str
) -> dict[str, Any]:
    """The full option set: ``given`` checked against ``table``, defaults filled in.

    Raises
    ------
    ConfigError
        Unknown option names (all named at once, with the known ones) or an
        invalid value.
    """
    given = {} if given is None else dict(given)
    known = {o.name: o for o in table}
    unknown = sorted(k for k in given if k not in known)
    if unknown:
        names = ", ".join(known) if known else "none"
        raise ConfigError(
            f"{owner}: unknown option(s) {', '.join(map(repr, unknown))}; known options: {names}"
        )
    return {name: opt.validate(given.get(name, opt.default), owner) for name, opt in known.items()}
