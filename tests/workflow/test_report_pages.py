"""Every report page type rendered once and checked for text outside the page and table
cells whose text overflows into the next cell (the checklist of ehd_pipeline.report).

The results files are synthetic (built here with the array and parameter names the
workflow writes, no fit is run), with long names and many parameters so that a layout
that only just fits real runs fails here; the checks use matplotlib's own text extents.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.table import Table

from ehd_pipeline import ForceCurve
from ehd_pipeline.data import FilmProfiles
from ehd_pipeline.io.results import (
    AnalysisRecord,
    Parameter,
    read_results,
    residual_arrays,
    write_results,
)
from ehd_pipeline.report import figures as fg
from ehd_pipeline.report.pdf import PDF_RC, report_sections

# renders ~25 pages once for the module (~15 s on a busy 2-core machine)
pytestmark = pytest.mark.slow

NM = 1e-9


def _curve(i):
    n = 400
    z = np.concatenate([np.linspace(3e-6, 2.4e-6, n // 2), np.linspace(2.4e-6, 3e-6, n // 2)])
    defl = np.where(z < 2.5e-6, (2.5e-6 - z), 0.0) + 1e-10 * np.sin(np.arange(n))
    return ForceCurve(
        {
            "time": np.arange(n) * 1e-3,
            "height_piezo": z,
            "deflection": defl,
            "segment": np.repeat([0, 1], n // 2),
        },
        {
            "spring_constant": 0.05,
            "speed_approach": 2e-6 * (i + 1),
            "path": f"a_very_long_file_name_of_curve_number_{i}_v0{i}000nm_s.txt",
        },
    )


def _fit_params(n_curves, extra=()):
    p = {
        "youngs_modulus": Parameter(
            1.01e6,
            2.4e3,
            "Pa",
            vary=True,
            min=1e2,
            max=1e10,
            init=3e6,
            uncertainty_terms={"discretisation": 2e3},
        ),
        "viscosity": Parameter(0.01, None, "Pa s", vary=False, init=0.01),
        "zero_offset": Parameter(-1.3e-9, 2e-10, "m", vary=True, min=-5e-8, max=5e-9, init=0.0),
        "surface_potential_product": Parameter(
            2.5e-3, 1e-4, "V^2", vary=True, min=-0.01, max=0.01, init=2.5e-3
        ),
    }
    for i in range(n_curves):
        p[f"drag_coefficient__{i}"] = Parameter(
            5e-7, 1e-7, "N s/m", vary=True, min=0, max=1e-3, init=0
        )
        p[f"baseline_offset__{i}"] = Parameter(
            1e-11, 2e-12, "N", vary=True, min=-np.inf, max=np.inf, init=0
        )
    for name in extra:
        p[name] = Parameter(1.0, 0.1, "", vary=True, min=0, max=2, init=1)
    return p


def _afm_file(path):
    rng = np.random.default_rng(0)
    nc = 4
    curves = [_curve(i) for i in range(nc)]
    records = []
    for i, c in enumerate(curves):
        z = c.height_piezo
        f = c.force
        app = np.arange(z.size) < z.size // 2
        records.append(
            AnalysisRecord(
                f"preprocess-{i}",
                measurements=(i,),
                parameters={
                    "contact_constant_compliance": Parameter(2.5e-6, 2e-10, "m"),
                    "contact_baseline_deviation": Parameter(2.5e-6 + 4e-7 * i, 1e-8, "m"),
                },
                arrays={
                    "force": (f, "N"),
                    "separation": (z - 2.5e-6, "m"),
                    "tip_position": (z - c.deflection, "m"),
                    "approach": (app, ""),
                    "retract": (~app, ""),
                },
            )
        )
    d = np.linspace(3e-9, 3e-7, 200)
    sep = np.tile(np.concatenate([d, d]), nc)
    ci = np.repeat(np.arange(nc), 400).astype(float)
    seg = np.tile(np.repeat([0.0, 1.0], 200), nc)
    model = 1e-9 * np.exp(-sep / 2e-8) * (1 + ci) * np.where(seg == 0, 1, -1)
    force = model + rng.normal(0, 2e-11, sep.size)
    arrays = {
        "separation": (sep, "m"),
        "force": (force, "N"),
        "model_force": (model, "N"),
        "curve_index": (ci, ""),
        "segment": (seg, ""),
        "velocity": (np.full(sep.size, 1e-6), "m/s"),
        **residual_arrays(force, model, 2e-11, "N", data_name="force", model_name="model_force"),
    }
    for k in ("hydrodynamic", "drag", "conservative", "baseline"):
        arrays[f"component_{k}"] = (model / 4, "N")
    arrays.update(
        {
            "fs_separation": (d, "m"),
            "fs_force": (1e-9 * np.exp(-d / 2e-8), "N"),
            "fs_lower": (0.9e-9 * np.exp(-d / 2e-8), "N"),
            "fs_upper": (1.1e-9 * np.exp(-d / 2e-8), "N"),
            "check_separation": (d[::40], "m"),
            "check_force_model_free": (1e-9 * np.exp(-d[::40] / 2e-8), "N"),
            "check_stderr_model_free": (np.full(5, 1e-11), "N"),
        }
    )
    records.append(
        AnalysisRecord(
            "fit-drainage+drag+dlvo+a_long_model_name",
            measurements=tuple(range(nc)),
            parameters=_fit_params(nc, ("a_parameter_with_a_very_long_name_indeed",)),
            arrays=arrays,
            settings={
                "model": "drainage+drag+dlvo",
                "fit_range": [3e-9, 3e-7],
                "fitted_separation": [3e-9, 3e-7],
            },
            statistics={"chisqr": 1024.0, "redchi": 1.07, "ndata": 958.0, "nfev": 43.0},
            status="at_bounds",
            message="parameter(s) at a bound: zero_offset (maximum 5e-09 m); "
            "their standard errors are not reliable " * 3,
        )
    )
    # the EHD fits: global (several curves) and one per curve
    ehd = {
        "separation": (sep[seg == 0], "m"),
        "force": (force[seg == 0], "N"),
        "model_force": (np.abs(model[seg == 0]), "N"),
        "rigid_force": (1.2 * np.abs(model[seg == 0]), "N"),
        "curve_index": (ci[seg == 0], ""),
        "velocity": (np.full(800, 2e-6), "m/s"),
        **residual_arrays(
            force[seg == 0],
            np.abs(model[seg == 0]),
            2e-11,
            "N",
            data_name="force",
            model_name="model_force",
        ),
    }
    for i in range(nc):
        md = np.linspace(7e-7, 3e-9, 300)
        ehd[f"model_separation_{i}"] = (md, "m")
        ehd[f"model_central_deformation_{i}"] = (2e-9 * np.exp(-md / 3e-8), "m")
    records.append(
        AnalysisRecord(
            "fit-ehd-global",
            measurements=tuple(range(nc)),
            parameters=_fit_params(nc),
            arrays=ehd,
            settings={"model": "ehd", "fit_range": [5e-9, 4e-7]},
            statistics={"chisqr": 958.0, "redchi": 1.01, "ndata": 958.0},
        )
    )
    one = {
        k: (v[0][ci[seg == 0] == 0], v[1])
        for k, v in ehd.items()
        if k in ("separation", "force", "model_force", "rigid_force")
    }
    one.update(
        residual_arrays(
            one["force"][0],
            one["model_force"][0],
            2e-11,
            "N",
            data_name="force",
            model_name="model_force",
        )
    )
    one["model_separation"] = ehd["model_separation_0"]
    one["model_central_deformation"] = ehd["model_central_deformation_0"]
    records.append(
        AnalysisRecord(
            "fit-ehd-0",
            measurements=(0,),
            parameters=_fit_params(1),
            arrays=one,
            settings={"model": "ehd"},
        )
    )
    conf = {
        "experiment": "an_experiment_with_a_long_identifier/and_a_subfolder",
        "run": "speeds",
        "experiment_yaml": {
            "instrument": "afm",
            "probe": {"radius": 0.014, "material": "glass sphere"},
            "fluid": {
                "name": "60 wt% glycerol in water",
                "viscosity": 0.01,
                "temperature": 298.15,
                "electrolyte_concentration": 1.0,
            },
            "wall": {
                "material": "PDMS 10:1, thick film, cured for two days at 80 C",
                "model": "half_space",
                "poisson_ratio": 0.5,
                "youngs_modulus": 3000000.0,
                "retardation_time": 0.0,
            },
        },
        "inputs": [
            {
                "path": c.metadata["path"],
                "sha256": "ab" * 32,
                "format": "ehd-text",
                "n_measurements": 1,
            }
            for c in curves
        ],
    }
    return write_results(path, measurements=curves, analyses=records, configuration=conf)


def _sfa_file(path, fit=True):
    r = np.linspace(0, 1e-4, 41)
    t = np.linspace(80, 190, 23)
    h = 3e-8 + (r[None, :] / 1e-4) ** 4 * 1e-6 + 1e-9 * np.cos(r[None, :] / 1e-5) / t[:, None]
    err = np.full(h.shape, 4e-10)
    fp = FilmProfiles(r, t, h, err, {}, {"path": "approach_profiles.csv"})
    recs = [
        AnalysisRecord(
            "profiles-0",
            measurements=(0,),
            arrays={
                "t": (t, "s"),
                "r": (r, "m"),
                "h": (h, "m"),
                "h_err": (err, "m"),
                "central_gap": (h[:, 0], "m"),
            },
        )
    ]
    if fit:
        mh = h + 2e-10
        rmin = np.where(np.arange(t.size) % 3 == 0, 1.3e-4, 0.0)  # jumps, outside the slit
        arrays = {
            "t": (t, "s"),
            "r": (r, "m"),
            "h": (h, "m"),
            "model_h": (mh, "m"),
            "rigid_h": (h * 1.5, "m"),
            "rigid_h0": (h[:, 0] * 1.5, "m"),
            "model_h0": (mh[:, 0], "m"),
            "model_w0": (np.linspace(7e-8, 6e-7, t.size), "m"),
            "model_r_hmin": (rmin, "m"),
            "model_dimpled": ((rmin > 0) * 1.0, ""),
            **residual_arrays(h, mh, err, "m", data_name="h", model_name="model_h"),
        }
        free = ("youngs_modulus", "zero_offset", "surface_potential_product")
        corr = np.array([[1.0, -0.93, 0.1], [-0.93, 1.0, 0.2], [0.1, 0.2, 1.0]])
        recs.append(
            AnalysisRecord(
                "fit-ehd",
                measurements=(0,),
                parameters=_fit_params(0),
                arrays=arrays,
                settings={"model": "ehd"},
                correlations=corr,
                correlated=free,
            )
        )
        nx, npx = 60, 300
        img = np.random.default_rng(1).random((nx, npx)).astype(np.float32)
        recs.append(
            AnalysisRecord(
                "feco-0",
                measurements=(0,),
                arrays={
                    "x": (np.linspace(-1e-4, 1e-4, nx), "m"),
                    "column_wavelength": (np.linspace(538.04e-9, 617.8e-9, npx), "m"),
                    "orders": (np.array([25.0, 24, 23, 22]), ""),
                    "frames": (np.array([24.0, 23]), ""),
                    "frame_times": (np.array([217.2, 187.2]), "s"),
                    "image_reference": (img, "counts"),
                    "image_frame": (img, "counts"),
                    "position_reference": (np.tile([20.0, 110, 200, 280], (nx, 1)), "px"),
                    "position_frame": (np.tile([25.0, 115, 205, 285], (nx, 1)), "px"),
                },
                statistics={"mica_thickness": 4.0001e-6, "resolved_fraction": 0.96},
                settings={
                    "flagged_frames": {
                        "0": "lost: fringes moved by 0.63 fringe spacings at "
                        "the centre row relative to the prediction from "
                        "the last good frame (> max_shift 0.4)"
                    }
                },
                message="4 fringe orders traced in 25 frames",
            )
        )
    else:  # a dynamic (oscillatory) fit page
        D = np.geomspace(5e-9, 5e-7, 30)
        g2 = 6 * np.pi * 0.1 * (0.01**2) * 2 * np.pi * 10 / D
        g1 = 0.2 * g2 * np.exp(-D / 5e-8)
        resid = np.concatenate([np.sin(D * 1e8), np.cos(D * 1e8)])
        recs.append(
            AnalysisRecord(
                "fit-dynamic",
                parameters=_fit_params(0),
                arrays={
                    "distance": (D, "m"),
                    "storage": (g1, "N/m"),
                    "loss": (g2, "N/m"),
                    "storage_err": (0.05 * g1, "N/m"),
                    "loss_err": (0.05 * g2, "N/m"),
                    "model_storage": (g1, "N/m"),
                    "model_loss": (g2, "N/m"),
                    "rigid_loss": (g2, "N/m"),
                    "residual": (resid, ""),
                },
                statistics={"crossover_distance": 4e-8, "frequency": 10.0, "redchi": 1.1},
                settings={"model": "dynamic", "free": ["youngs_modulus"]},
            )
        )
    conf = {
        "experiment": "sfa",
        "run": "approach",
        "experiment_yaml": {
            "instrument": "sfa",
            "probe": {"radius": 0.014},
            "fluid": {"viscosity": 0.194},
            "wall": {"model": "layer", "thickness": 3e-5, "youngs_modulus": 2e6},
        },
    }
    return write_results(path, measurements=[fp], analyses=recs, configuration=conf)


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    """(label, Figure) of every page type, rendered once for the module."""
    d = tmp_path_factory.mktemp("pages")
    out = []
    with matplotlib.rc_context(PDF_RC):
        for res in (
            read_results(_afm_file(d / "afm.h5")),
            read_results(_sfa_file(d / "sfa.h5")),
            read_results(_sfa_file(d / "measured.h5", fit=False)),
        ):
            for title, make in report_sections(res):
                out.append((f"{res.path.stem}:{title}", make()))
        df = pd.DataFrame(
            [
                {
                    "experiment": "e",
                    "run": f"run{i}",
                    "analysis": "fit-drainage+drag+dlvo+a_long_model_name",
                    "status": "success",
                    "source": "folder/a_very_long_file_name_of_curve_v05000nm_s.txt",
                    "curve_index": i,
                    "fit_range_min [m]": 3e-9,
                    "youngs_modulus [Pa]": 1.01e6 * (i + 1),
                    "youngs_modulus_stderr [Pa]": 2.4e3,
                    **{f"parameter_number_{k} [m]": 1e-9 * k for k in range(12)},
                }
                for i in range(9)
            ]
        )
        out += [(f"summary-{k}", f) for k, f in enumerate(fg.summary_table_pages(df))]
        for _, fig in out:
            fig.canvas.draw()  # once: the tests read the extents of what was drawn
    return out


def test_every_page_type_is_rendered(pages):
    kinds = {
        label.split(":")[1].split("-")[0] if ":" in label else label.split("-")[0]
        for label, _ in pages
    }
    assert {
        "overview",
        "parameters",
        "curves",
        "contact",
        "fit",
        "components",
        "conservative",
        "ehd",
        "profiles",
        "central_gap",
        "feco",
        "measured",
        "dynamic",
        "summary",
    } <= kinds


def _outside(bb, page, tol=1.0) -> bool:
    return (
        bb.x0 < page.x0 - tol
        or bb.x1 > page.x1 + tol
        or bb.y0 < page.y0 - tol
        or bb.y1 > page.y1 + tol
    )


def test_no_text_outside_the_page(pages):
    """Every drawn artist (axes with their tick labels, labels, titles, legends; figure
    texts; tables) lies inside the page (matplotlib's extents of what it drew)."""
    bad = []
    for label, fig in pages:
        r = fig.canvas.get_renderer()
        page = fig.bbox
        for t in set(fig.texts) | ({fig._suptitle} if fig._suptitle is not None else set()):
            bb = t.get_window_extent(r)
            if t.get_text().strip() and _outside(bb, page):
                bad.append(
                    f"{label}: {t.get_text()[:50]!r} at x {bb.x0:.0f}-{bb.x1:.0f}, "
                    f"y {bb.y0:.0f}-{bb.y1:.0f} (page {page.x1:.0f} x {page.y1:.0f})"
                )
        for ax in fig.axes:
            bb = ax.get_tightbbox(r)
            if bb is not None and _outside(bb, page):
                what = ax.get_title() or ax.get_ylabel() or ax.get_xlabel() or "an axes"
                bad.append(
                    f"{label}: axes {what[:40]!r} spans x {bb.x0:.0f}-{bb.x1:.0f}, "
                    f"y {bb.y0:.0f}-{bb.y1:.0f} (page {page.x1:.0f} x {page.y1:.0f})"
                )
    assert not bad, "\n".join(bad)


def test_table_cell_text_stays_in_its_cell(pages):
    bad, n_cells = [], 0
    for label, fig in pages:
        r = fig.canvas.get_renderer()
        for tab in fig.findobj(Table):
            for (row, col), cell in tab.get_celld().items():
                text = cell.get_text()
                if not text.get_text():
                    continue
                n_cells += 1
                cb, tb = cell.get_window_extent(r), text.get_window_extent(r)
                if (
                    tb.x0 < cb.x0 - 0.5
                    or tb.x1 > cb.x1 + 0.5
                    or tb.y0 < cb.y0 - 0.5
                    or tb.y1 > cb.y1 + 0.5
                ):
                    bad.append(f"{label}: cell ({row}, {col}) {text.get_text()!r} overflows")
    assert n_cells > 300
    assert not bad, "\n".join(bad[:20])


def test_no_two_texts_of_a_page_overlap_in_the_tables_and_text_blocks(pages):
    """Tables of one page do not overlap each other or the page-1 text block."""
    bad = []
    for label, fig in pages:
        r = fig.canvas.get_renderer()
        boxes = [t.get_window_extent(r) for t in fig.texts] + [
            tab.get_window_extent(r) for tab in fig.findobj(Table)
        ]
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                ov_x = min(a.x1, b.x1) - max(a.x0, b.x0)
                ov_y = min(a.y1, b.y1) - max(a.y0, b.y0)
                if ov_x > 1 and ov_y > 1:
                    bad.append(f"{label}: blocks {i} and {j} overlap")
    assert not bad, "\n".join(bad)


def test_radius_of_the_minimum_gap_is_never_outside_the_measured_range(pages):
    fig = dict(pages)["sfa:central_gap:fit-ehd"]
    twin = fig.axes[-1]
    y = np.concatenate([ln.get_ydata() for ln in twin.get_lines()])
    assert np.all(np.isnan(y) | (y <= 100.0 + 1e-9))  # r max 100 um; the model said 130


def test_values_and_errors_share_a_cell_with_round_numbers():
    assert fg.format_value(9.9968e5, 1.4e3, "Pa") == "999.7 ± 1.4 kPa"
    assert fg.format_value(8.9e5, 2.3e5, "Pa") == "890 ± 230 kPa"
    assert fg.format_quantity(0.014, "m") == "14 mm"
    assert fg.format_quantity(1.4e-2 * 1e6, "") == "14000"
