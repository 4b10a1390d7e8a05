r"""Refractive-index dispersion given as data: Cauchy coefficients or a (lambda, mu) table.

A sidecar's ``interferometer`` materials (``medium``, ``mica``, ``backing``, each film's
``material``) are one of

* a material name of :func:`ehd_pipeline.physics.optical.refractive_index`
  (``mica`` = ``mica_gamma``, ``mica_beta``, ``water``, ``tetradecane``, ``pdms``, ...);
* a constant index (a number; NaN/inf, values below 1 or above :data:`MAX_INDEX` are
  refused: a dielectric's refractive index is > 1);
* ``{cauchy: [A, B, C, ...], wavelength_unit: angstrom | nm | um | m}``:
  :math:`\mu(\lambda) = A + B/\lambda^2 + C/\lambda^4 + \dots` with :math:`\lambda` in that
  unit (default ``angstrom``, the SFA literature's: mica
  :math:`\mu_\gamma = 1.5757 + 5.89\times10^5/\lambda^2` is ``{cauchy: [1.5757, 5.89e5]}``);
* ``{table: [[lambda, mu], ...], wavelength_unit: nm}``: a measured dispersion, at
  least 3 rows, strictly increasing wavelengths, interpolated with a shape-preserving
  cubic (PCHIP); outside the table it is not extrapolated (an error names the range).

In the Python API every model also takes a callable ``wavelength [m] -> index``;
:class:`Cauchy` and :class:`Tabulated` are such callables that also say what they are
(``to_config`` gives the sidecar form back).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["MAX_INDEX", "Cauchy", "Tabulated", "index_from_config"]

#: Largest plausible refractive index of a transparent layer of an SFA interferometer.
MAX_INDEX = 3.0
_UNITS = {"angstrom": 1e-10, "a": 1e-10, "nm": 1e-9, "um": 1e-6, "m": 1.0}
_CHECK = np.linspace(380e-9, 800e-9, 43)  # the visible range the index must be sane in


def _unit(value, key) -> float:
    u = str(value).strip().lower()
    if u not in _UNITS:
        raise ConfigError(f"{key}.wavelength_unit: {value!r} is not one of angstrom, nm, um, m")
    return _UNITS[u]


class Cauchy:
    r"""Cauchy dispersion :math:`\mu = \sum_k c_k / \lambda^{2k}` (``lambda`` in ``unit``).

    Parameters
    ----------
    coefficients : sequence of float
        ``[A, B, C, ...]``, at least one, finite.
    wavelength_unit : str
        ``angstrom`` (default), ``nm``, ``um`` or ``m``: the unit of :math:`\lambda` in the
        formula.
    """

    def __init__(
        self,
        coefficients: Sequence[float],
        wavelength_unit: str = "angstrom",
        *,
        key: str = "cauchy",
    ):
        c = np.asarray(coefficients, dtype=float).ravel()
        if c.size == 0 or not np.all(np.isfinite(c)):
            raise ConfigError(
                f"{key}: Cauchy coefficients must be finite numbers [A, B, ...], "
                f"got {list(coefficients)!r}"
            )
        self.coefficients = tuple(float(v) for v in c)
        self.wavelength_unit = str(wavelength_unit).lower()
        self._scale = _unit(wavelength_unit, key.rsplit(".", 1)[0] if "." in key else key)

    def __call__(self, wavelength) -> np.ndarray:
        lam = np.asarray(wavelength, dtype=float) / self._scale
        inv2 = 1.0 / lam**2
        out = np.zeros(lam.shape)
        for k, c in enumerate(self.coefficients):
            out = out + c * inv2**k
        return out

    def to_config(self) -> dict:
        return {"cauchy": list(self.coefficients), "wavelength_unit": self.wavelength_unit}

    def __repr__(self) -> str:
        return f"Cauchy({list(self.coefficients)!r}, wavelength_unit={self.wavelength_unit!r})"


class Tabulated:
    """A measured dispersion: PCHIP through ``(wavelength [m], index)`` rows, no extrapolation."""

    def __init__(self, wavelengths, indices, *, key: str = "table", unit_name: str = "m"):
        from scipy.interpolate import PchipInterpolator

        lam = np.asarray(wavelengths, dtype=float).ravel()
        mu = np.asarray(indices, dtype=float).ravel()
        if lam.size < 3 or lam.size != mu.size:
            raise ConfigError(
                f"{key}: a dispersion table needs at least 3 [wavelength, index] "
                f"rows, got {lam.size}"
            )
        if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(mu))):
            raise ConfigError(f"{key}: the table has NaN or infinite values")
        if np.any(lam <= 0) or np.any(np.diff(lam) <= 0):
            raise ConfigError(
                f"{key}: the table's wavelengths must be positive and strictly increasing"
            )
        self.wavelengths = lam
        self.indices = mu
        self.unit_name = unit_name
        self._key = key
        self._f = PchipInterpolator(lam, mu, extrapolate=False)

    def __call__(self, wavelength) -> np.ndarray:
        lam = np.asarray(wavelength, dtype=float)
        fin = lam[np.isfinite(lam)]
        if fin.size and (
            fin.min() < self.wavelengths[0] * (1 - 1e-12)
            or fin.max() > self.wavelengths[-1] * (1 + 1e-12)
        ):
            raise ConfigError(
                f"{self._key}: wavelength {float(fin.min()) * 1e9:.1f}-"
                f"{float(fin.max()) * 1e9:.1f} nm is outside the dispersion "
                f"table's {self.wavelengths[0] * 1e9:.1f}-"
                f"{self.wavelengths[-1] * 1e9:.1f} nm (not extrapolated)"
            )
        return np.asarray(self._f(np.clip(lam, self.wavelengths[0], self.wavelengths[-1])))

    def to_config(self) -> dict:
        s = _UNITS.get(self.unit_name, 1.0)
        return {
            "table": [[float(a) / s, float(b)] for a, b in zip(self.wavelengths, self.indices)],
            "wavelength_unit": self.unit_name,
        }

    def __repr__(self) -> str:
        return (
            f"Tabulated({self.wavelengths.size} rows, {self.wavelengths[0] * 1e9:.1f}-"
            f"{self.wavelengths[-1] * 1e9:.1f} nm)"
        )


def _check_plausible(index_fn, key, lam=_CHECK):
    mu = np.real(np.asarray(index_fn(lam), dtype=complex))
    ok = np.isfinite(mu)
    if not ok.all() or mu.min() < 1.0 or mu.max() > MAX_INDEX:
        bad = mu[~ok][0] if not ok.all() else (mu.min() if mu.min() < 1.0 else mu.max())
        raise ConfigError(
            f"{key}: refractive index {bad:.4g} in 380-800 nm is impossible for "
            f"a layer of the interferometer (must be finite, >= 1 and <= "
            f"{MAX_INDEX:g}); check the coefficients and wavelength_unit"
        )


def index_from_config(value, key: str = "material"):
    """A material of the sidecar as what the interferometer models take.

    Parameters
    ----------
    value : str, number, mapping or callable
        See the module docstring.
    key : str
        Where the value came from (``interferometer.medium``), for the error messages.

    Returns
    -------
    str, float or callable
        The name (checked to be known), the constant index, or a :class:`Cauchy` /
        :class:`Tabulated` (or the given callable, checked to be plausible).

    Raises
    ------
    ConfigError
        Unknown name; a number that is NaN, infinite, < 1 or > :data:`MAX_INDEX`; a bad
        Cauchy/table block; a model whose index in 380-800 nm is not plausible.
    """
    if isinstance(value, bool):
        raise ConfigError(f"{key}: {value!r} is not a material (name, index, cauchy or table)")
    if isinstance(value, str):
        from ..physics.optical import refractive_index

        try:
            refractive_index(value, 550e-9)
        except ConfigError as exc:
            raise ConfigError(f"{key}: {exc}") from None
        return value
    if isinstance(value, (int, float, np.number)):
        v = float(value)
        if not math.isfinite(v) or v < 1.0 or v > MAX_INDEX:
            raise ConfigError(
                f"{key}: refractive index {value!r} is impossible (must be a finite "
                f"number >= 1 and <= {MAX_INDEX:g}, e.g. 1.333 for water)"
            )
        return v
    if isinstance(value, Mapping):
        extra = set(value) - {"cauchy", "table", "wavelength_unit"}
        if extra or (("cauchy" in value) == ("table" in value)):
            raise ConfigError(
                f"{key}: give either {{cauchy: [A, B, ...], wavelength_unit}} or "
                f"{{table: [[wavelength, index], ...], wavelength_unit}}"
                + (f"; unknown keys {sorted(extra)}" if extra else "")
            )
        if "cauchy" in value:
            coef = value["cauchy"]
            if not isinstance(coef, (list, tuple)):
                raise ConfigError(f"{key}.cauchy: a list of coefficients [A, B, ...], got {coef!r}")
            model = Cauchy(coef, value.get("wavelength_unit", "angstrom"), key=f"{key}.cauchy")
        else:
            rows = value["table"]
            unit = value.get("wavelength_unit", "nm")
            scale = _unit(unit, key)
            try:
                arr = np.asarray(rows, dtype=float)
            except (TypeError, ValueError):
                raise ConfigError(
                    f"{key}.table: rows must be [wavelength, index] numbers"
                ) from None
            if arr.ndim != 2 or arr.shape[1] != 2:
                raise ConfigError(f"{key}.table: rows must be [wavelength, index] pairs")
            model = Tabulated(
                arr[:, 0] * scale, arr[:, 1], key=f"{key}.table", unit_name=str(unit).lower()
            )
            lam = _CHECK[(_CHECK >= model.wavelengths[0]) & (_CHECK <= model.wavelengths[-1])]
            _check_plausible(model, key, lam if lam.size else model.wavelengths)
            return model
        _check_plausible(model, key)
        return model
    if callable(value):
        _check_plausible(value, key)
        return value
    raise ConfigError(
        f"{key}: {value!r} is not a material (a name, a refractive index, "
        "{cauchy: [...]} or {table: [...]})"
    )
