"""The dynamic-response CSV format: round trip, units, raw lock-in columns, errors."""

import math

import numpy as np
import pytest

import ehd_pipeline as ehd
from ehd_pipeline.data import DynamicResponse
from ehd_pipeline.errors import FormatError
from ehd_pipeline.io.dynamic_csv import write_dynamic_csv
from ehd_pipeline.io.registry import find_format


def _resp(**kw):
    D = np.array([10e-9, 100e-9, 1e-6])
    return DynamicResponse(
        distance=D,
        storage=np.array([5.0, 0.5, 0.01]),
        loss=np.array([40.0, 4.0, 0.4]),
        frequency=120.0,
        storage_err=np.full(3, 0.01),
        loss_err=np.full(3, 0.02),
        amplitude=1e-9,
        metadata={"radius_of_curvature": 2e-2, "viscosity": 1e-3, **kw},
    )


def test_round_trip(tmp_path):
    p = write_dynamic_csv(_resp(), tmp_path / "dyn.csv")
    assert find_format(p).name == "dynamic-csv"
    (r,) = ehd.load(p)
    a = _resp()
    for k in ("distance", "storage", "loss", "storage_err", "loss_err"):
        np.testing.assert_allclose(getattr(r, k), getattr(a, k), rtol=3e-16, atol=0)
    assert r.frequency == 120.0 and r.amplitude == 1e-9
    assert r.metadata["radius_of_curvature"] == 2e-2 and r.metadata["format"] == "dynamic-csv"


def test_raw_lock_in_columns_and_units(tmp_path):
    p = tmp_path / "raw.csv"
    p.write_text(
        "# ehd_format: dynamic-response\n# frequency: 0.2 [kHz]\n"
        "# viscosity: 1 [mPa s]\n"
        "distance [um], force_amplitude [nN], drive_amplitude [nm], phase [deg]\n"
        "1.0, 40.0, 1.0, -90\n2.0, 20.0, 1.0, -135\n",
        encoding="utf-8",
    )
    (r,) = ehd.load(p)
    assert r.frequency == 200.0 and r.metadata["viscosity"] == pytest.approx(1e-3)
    np.testing.assert_allclose(r.distance, [1e-6, 2e-6])
    # G = -(|F|/|delta|) e^{i phase}: -90 deg is purely dissipative
    np.testing.assert_allclose(r.loss, [40.0, 20.0 * math.sin(math.radians(135))], rtol=1e-12)
    np.testing.assert_allclose(r.storage, [0.0, 20.0 * math.cos(math.radians(45))], atol=1e-12)


@pytest.mark.parametrize(
    "body, msg",
    [
        ("distance [nm], storage [N/m], loss [N/m]\n1, 2, 3\n", "frequency"),
        ("# frequency: 10 [Hz]\ndistance [nm], storage [N/m]\n1, 2\n", "come together"),
        (
            "# frequency: 10 [Hz]\ndistance [nm], storage [N/m], loss [N/m], color\n1,2,3,4\n",
            "unknown column 'color'",
        ),
        (
            "# frequency: 10 [Hz]\ndistance [nm], storage [kN/m], loss [N/m]\n1, 2, 3\n",
            "unknown unit",
        ),
        ("# frequency: 10 [Hz]\ndistance [nm], storage [N/m], loss [N/m]\n1, nan, 3\n", "finite"),
        ("# frequency: -10 [Hz]\ndistance [nm], storage [N/m], loss [N/m]\n1, 2, 3\n", "frequency"),
        (
            "# frequency: 10 [Hz]\ndistance [nm], storage [N/m], loss [N/m], loss_err [N/m], "
            "storage_err [N/m]\n1, 2, 3, 0, 1\n",
            "uncertainties",
        ),
    ],
)
def test_bad_files_name_the_field(tmp_path, body, msg):
    p = tmp_path / "bad.csv"
    p.write_text("# ehd_format: dynamic-response\n" + body, encoding="utf-8")
    with pytest.raises(FormatError, match=msg) as ei:
        ehd.load(p)
    assert "bad.csv" in str(ei.value)


def test_other_csv_formats_are_not_taken(tmp_path):
    p = tmp_path / "profile.csv"
    p.write_text("t [s], r [um], h [nm]\n0, 0, 10\n", encoding="utf-8")
    assert find_format(p).name == "sfa-csv"
