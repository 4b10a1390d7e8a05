"""Deformation map (ehd map): limits, monotonicity, small-deformation closed form, outcomes.

On reduced grids of moduli and velocities (the full presets run in `ehd map`):
stiff walls give w0/h0 -> 0 and F/F_rigid -> 1; w0/h0 grows as E falls and as the
velocity rises; where the deformation is small it agrees with the first-order closed
form w0/D = 5.234 eps of physics.reference; points that do not reach 20 nm are kept
and marked.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from ehd_pipeline import cli
from ehd_pipeline.errors import ParameterError
from ehd_pipeline.physics import reference as ref
from ehd_pipeline.solver import deformation_map as dm

MODULI = (1e3, 1e5, 1e6, 1e7, 1e8, 1e10)
VELOCITIES = (1e-6, 1e-4, 1e-3)


@pytest.fixture(scope="module")
def afm():
    return dm.deformation_map("afm", moduli=MODULI, velocities=VELOCITIES)


@pytest.mark.slow
def test_stiff_wall_limit(afm):
    j = MODULI.index(1e10)
    assert np.all(afm.outcome[:, j] == "ok")
    assert np.all(afm.w0_over_h0[:, j] < 2e-4)
    assert np.all(afm.w0_over_h0[:, j] > 0)
    np.testing.assert_allclose(afm.force_ratio[:, j], 1.0, atol=5e-4)
    # the rigid force itself is Taylor's at the actual approach speed (self-consistent V)
    assert np.all(afm.approach_speed < np.asarray(VELOCITIES))  # the spring lags
    assert np.all(afm.approach_speed > 0.5 * np.asarray(VELOCITIES))


@pytest.mark.slow
def test_monotone_in_modulus_and_velocity(afm):
    reached = afm.reached
    w = afm.w0_over_h0
    for i in range(len(VELOCITIES)):  # falls as E rises
        sel = reached[i]
        assert sel.sum() >= 4
        assert np.all(np.diff(w[i][sel]) < 0)
    for j in range(len(MODULI)):  # rises with the velocity
        sel = reached[:, j]
        if sel.sum() >= 2:
            assert np.all(np.diff(w[:, j][sel]) > 0)


@pytest.mark.slow
def test_small_deformation_closed_form(afm):
    sd = afm.small_deformation
    small = afm.reached & (sd < 0.01)
    assert small.sum() >= 8
    # first order: the relative deviation is O(eps); plus ~1e-3 numerical error
    dev = np.abs(afm.w0_over_h0[small] / sd[small] - 1)
    assert np.all(dev < 3 * sd[small] + 3e-3), dev
    # the closed form itself, recomputed independently for one point
    i, j = VELOCITIES.index(1e-4), MODULI.index(1e8)
    eps = ref.deformation_parameter(
        20e-9, 5e-6, dm.WATER_VISCOSITY, afm.approach_speed[i], 1e8, 0.5
    )
    assert sd[i, j] == pytest.approx(3 * math.sqrt(2) * math.pi**2 / 8 * eps, rel=1e-12)


@pytest.mark.slow
def test_unreached_points_are_marked_not_dropped(afm, tmp_path):
    i, j = VELOCITIES.index(1e-3), MODULI.index(1e3)
    # 1 kPa at 1 mm/s: the wall wraps around the sphere, the rim closes first
    assert afm.outcome[i, j] == "rim_contact"
    assert not afm.reached[i, j]
    assert math.isnan(afm.w0_over_h0[i, j]) and math.isnan(afm.force_ratio[i, j])
    assert "central gap not reached" in afm.messages[i, j]
    assert afm.minimum_gap[i, j] < 1e-9 < 20e-9 < afm.separation[i, j] + afm.w0[i, j]
    path = tmp_path / "map.csv"
    dm.write_csv(afm, path)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(MODULI) * len(VELOCITIES)
    bad = [r for r in rows if r["outcome"] == "rim_contact"]
    assert bad and all(r["w0_over_h0"] == "nan" for r in bad)
    assert {r["outcome"] for r in rows} <= set(dm.OUTCOMES)


def test_sfa_preset_limits():
    m = dm.deformation_map("sfa", moduli=(1e7, 1e10), velocities=(1e-7,))
    assert list(m.outcome[0]) == ["ok", "ok"]
    assert m.w0_over_h0[0, 1] < 2e-3 < m.w0_over_h0[0, 0]
    assert m.force_ratio[0, 1] == pytest.approx(1.0, abs=2e-3)
    assert m.w0_over_h0[0, 1] == pytest.approx(m.small_deformation[0, 1], rel=1e-2)


def test_bad_arguments():
    with pytest.raises(ParameterError, match="preset"):
        dm.deformation_map("stm")
    with pytest.raises(ParameterError, match="moduli"):
        dm.deformation_map("afm", moduli=(-1.0,))
    with pytest.raises(ParameterError, match="central_gap"):
        dm.deformation_map("afm", moduli=(1e6,), central_gap=1e-6)


@pytest.mark.slow
def test_cli_map(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(dm, "DEFAULT_MODULI", (1e5, 1e9))
    monkeypatch.setitem(
        dm.PRESETS,
        "afm",
        dm.MapPreset("afm", 5e-6, 1.0, (1e-4,), 400e-9, "colloid-probe AFM (reduced)"),
    )
    out, table = tmp_path / "map.png", tmp_path / "map.csv"
    assert cli.main(["map", "--preset", "afm", "-o", str(out), "--csv", str(table)]) == 0
    assert out.stat().st_size > 1000
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["youngs_modulus [Pa]"]) for r in rows] == [1e5, 1e9]
    err = capsys.readouterr().err
    assert "runs" in err and "2 of 2 points reached" in err
    # an existing output is not replaced without --force
    assert cli.main(["map", "--preset", "afm", "--csv", str(table)]) == 2
    assert "--force" in capsys.readouterr().err
    # without outputs: a table on stdout
    assert cli.main(["map", "--preset", "afm"]) == 0
    assert "outcome" in capsys.readouterr().out
