"""Refractive-index models: literature values, interpolation, errors."""

import numpy as np
import pytest

from ehd_pipeline.errors import ConfigError
from ehd_pipeline.physics.optical import MATERIALS, material_range, refractive_index

NA_D = 589.2938e-9


@pytest.mark.parametrize(
    "material, value, tol",
    [
        ("water", 1.3330, 4e-4),  # 20-25 degC handbook value at the sodium D line
        ("glass", 1.5168, 1e-4),  # N-BK7 n_d
        ("tetradecane", 1.4290, 1e-4),
        ("pdms", 1.4118, 1e-4),
        ("air", 1.000277, 1e-9),
    ],
)
def test_literature_values_at_sodium_d(material, value, tol):
    n = refractive_index(material, NA_D)
    assert n.shape == ()
    assert abs(n.real - value) < tol
    assert n.imag == 0


def test_mica_cauchy_and_birefringence():
    lam = np.array([450e-9, 550e-9, 650e-9])
    g = refractive_index("mica_gamma", lam).real
    b = refractive_index("mica_beta", lam).real
    assert np.allclose(g, 1.5846 + 4.76e5 / (lam * 1e10) ** 2, rtol=0, atol=1e-12)
    assert np.allclose(g - b, 0.0052, atol=1e-12)
    assert np.all(np.diff(g) < 0)  # normal dispersion
    assert np.array_equal(refractive_index("mica", lam), refractive_index("mica_gamma", lam))


def test_silver_reproduces_johnson_christy_table_and_is_smooth():
    for lam_um, n, k in [(0.4509, 0.04, 2.657), (0.5486, 0.06, 3.586), (0.6595, 0.05, 4.483)]:
        v = refractive_index("silver", lam_um * 1e-6)
        assert v.real == pytest.approx(n, abs=1e-12) and v.imag == pytest.approx(k, abs=1e-12)
    lam = np.linspace(400e-9, 800e-9, 4001)
    v = refractive_index("silver", lam)
    assert np.all(np.diff(v.imag) > 0)  # k grows monotonically in the visible
    assert np.all(v.real > 0) and np.all(v.real < 0.08)
    # continuous first derivative across a table point (PCHIP), unlike a linear interpolant
    knot, h = 0.5486e-6, 1e-11  # a linear interpolant would jump by 15 % here
    left = (refractive_index("silver", knot) - refractive_index("silver", knot - h)).imag / h
    right = (refractive_index("silver", knot + h) - refractive_index("silver", knot)).imag / h
    assert abs(left - right) < 1e-2 * abs(left)


def test_numbers_are_constant_indices_and_nan_propagates():
    lam = np.array([[400e-9, np.nan], [1e-3, 600e-9]])
    v = refractive_index(1.45, lam)
    assert v.shape == lam.shape
    assert np.isnan(v[0, 1]) and v[1, 0] == 1.45
    v = refractive_index(0.1 + 3j, 5e-7)
    assert v == 0.1 + 3j
    w = refractive_index("water", [np.nan, 5e-7])
    assert np.isnan(w[0]) and np.isfinite(w[1])


def test_unknown_material_lists_the_known_names():
    with pytest.raises(ConfigError) as err:
        refractive_index("unobtainium", 5e-7)
    for name in MATERIALS:
        assert name in str(err.value)
    with pytest.raises(ConfigError):
        refractive_index(None, 5e-7)


def test_out_of_range_names_the_range():
    lo, hi = material_range("silver")
    assert lo == pytest.approx(354.2e-9) and hi == pytest.approx(821.1e-9)
    with pytest.raises(ConfigError, match=r"354\.2-821\.1 nm"):
        refractive_index("silver", [500e-9, 900e-9])
    with pytest.raises(ConfigError, match="nm"):
        refractive_index("mica", 200e-9)
    with pytest.raises(ConfigError):
        refractive_index("water", -5e-7)
    with pytest.raises(ConfigError, match="k must be >= 0"):
        refractive_index(1.5 - 0.1j, 5e-7)


def test_case_and_aliases():
    assert refractive_index("Silver", 5e-7) == refractive_index("ag", 5e-7)
    assert refractive_index("BK7", 5e-7) == refractive_index("glass", 5e-7)
    assert refractive_index("vacuum", 5e-7) == 1.0
