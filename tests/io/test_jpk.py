"""JPK files: the sign convention of heights, deflection and tip position, on real data.

Facts used (from the files themselves):

* JPK's "nominal" piezo height is ``1e-4 m - 1e-6 m/V x volts``: it falls
  while the piezo extends towards the sample, so heights point away from
  the sample and decrease during the approach (extend) segment.
* vDeflection is positive under a repulsive force (the force rises at the
  end of the approach).
* In contact, the cantilever and the sample are springs in series: when the
  base moves down by dz, the tip moves down by the part of dz the sample
  yields, never by more. So |d tip / d height| <= 1 with tip = height +
  deflection; tip = height - deflection would give a slope above 1.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

import ehd_pipeline as ehd

# (the QI file is not among them: with its 0.1 nN setpoint only 3-4 points per curve are in
# contact, too few for a slope)
JPK_FILES = [
    "fmt-jpk-fd_spot3-0192.jpk-force",
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
]
# the same check on the other real files that have a spring constant
OTHER_FILES = [
    "fmt-igor-fd_SiN_FD_plot.ibw",
    "fmt-hdf5-fd_version_0.13.3.h5",
    "fmt-tab-fd_version_0.13.3.tab",
]


def _contact_slope(curve, values, height):
    """Slope d values / d height over the upper 40 % of the approach force."""
    appr = curve.segment == 0
    if not np.any(curve.segment == 1):  # Igor: one segment; the approach ends at max force
        appr = np.arange(len(curve)) <= int(np.argmax(curve.force))
    f = curve.force[appr]
    contact = f > f.min() + 0.6 * np.ptp(f)
    assert contact.sum() >= 5
    return np.polyfit(height[appr][contact], values[appr][contact], 1)[0]


def test_jpk_header_heights_point_away_from_the_sample(shared_afm):
    path = shared_afm("fmt-jpk-fd_spot3-0192.jpk-force")
    with zipfile.ZipFile(path) as z:
        text = z.read("segments/0/segment-header.properties").decode("latin-1")
    props = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
    key = "channel.height.conversion-set.conversion.nominal.scaling.multiplier"
    assert float(props[key]) == -1.0e-6  # m per piezo volt: extending lowers the height
    curve = ehd.load(path)[0]
    appr = curve.segment == 0
    for h in (curve.height_piezo, curve.height_measured):
        assert h[appr][0] - h[appr][-1] > 2e-6  # a 2.7 um (piezo) / 5 um (sensor) ramp, downwards
    f = curve.force[appr]
    assert f[-1] - np.median(f[:200]) > 3e-9  # repulsive at the end of the approach: positive


@pytest.mark.parametrize("name", JPK_FILES + OTHER_FILES)
def test_tip_moves_by_less_than_the_base_in_contact(shared_afm, name):
    for curve in ehd.load(shared_afm(name))[:2]:
        for which in ("measured", "piezo"):
            h = curve.height_measured if which == "measured" else curve.height_piezo
            if h is None:
                continue
            tip = curve.tip_position(which)
            np.testing.assert_allclose(tip, h + curve.deflection, rtol=0, atol=0)
            slope = _contact_slope(curve, tip, h)
            assert 0.0 <= slope <= 1.0, (name, which, slope)
            # the opposite sign would make the tip outrun the base
            wrong = _contact_slope(curve, h - curve.deflection, h)
            assert wrong > 1.0, (name, which, wrong)


def test_separation_is_positive_out_of_contact(shared_afm):
    """Far from the surface the tip is above its contact position: separation > 0."""
    curve = ehd.load(shared_afm("fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    appr = curve.segment == 0
    tip = curve.tip_position()[appr]
    f = curve.force[appr]
    contact = int(np.argmax(f > f.min() + 0.5 * np.ptp(f)))
    assert np.all(tip[: contact // 2] - tip[contact] > 0)
