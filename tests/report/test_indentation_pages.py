"""The report pages of indentation fits: the single-curve page and the map page.

The single-curve record is a real fit (:func:`ehd_pipeline.analysis.indentation.fit_indentation`
of a synthetic Hertz curve, E = 10 kPa); the map records are built here with the array
names the workflow writes (``map-<model>``: 2-D maps, ``status`` codes, ``example_<j>_*``
curves), so these tests run in a few seconds without data. The pages are checked on the
matplotlib Figure objects (scales, aspect, legends, axes), not on pixels. With the shared
data, the same pages are built from ``ehd fit`` results files of real curves.
"""

from __future__ import annotations

import warnings

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import LogNorm
from matplotlib.patches import Polygon, Rectangle

from ehd_pipeline import ForceCurve
from ehd_pipeline.io.results import AnalysisRecord, read_results, write_results
from ehd_pipeline.report.indentation import indentation_fit_figure
from ehd_pipeline.report.maps import map_figure
from ehd_pipeline.report.pdf import PDF_RC, build_report, report_sections
from ehd_pipeline.workflow._map import STATUS_CODES

K, R, E_TRUE, NU = 0.05, 5e-6, 1e4, 0.5
#: a long message, as the map screen writes it (one curve per status with its reason)
MESSAGE = (
    "9 of 12 curves fitted; preprocessing_failed: e.g. curve 3: the contact stage found no "
    "onset on the approach segment because the baseline noise is larger than the signal "
    "over the whole segment; singular_covariance: e.g. curve 7: the covariance matrix of "
    "the fit is singular (youngs_modulus and zero_offset are fully correlated); "
    "too_few_points: e.g. curve 11: 12 points in contact, 40 needed. " * 2
).strip()


def _hertz_curve(E=E_TRUE, seed=1, n=1200):
    """A Hertz paraboloid indentation (E, R = 5 um, k = 0.05 N/m) with 20 pN noise."""
    z = np.concatenate([np.linspace(3e-6, 2.2e-6, n // 2), np.linspace(2.2e-6, 3e-6, n // 2)])
    d = np.clip(2.5e-6 - z, 0, None)
    a = 4 / 3 * E / (1 - NU**2) * np.sqrt(R)
    delta = np.zeros_like(d)  # delta + F(delta) / k = the piezo travel past the contact
    for _ in range(100):
        g = delta + a * delta**1.5 / K - d
        delta = np.clip(delta - g / (1 + 1.5 * a * np.sqrt(delta + 1e-30) / K), 0, None)
    defl = a * delta**1.5 / K + np.random.default_rng(seed).normal(0, 2e-11 / K, n)
    return ForceCurve(
        {
            "time": np.arange(n) * 1e-3,
            "height_piezo": z,
            "deflection": defl,
            "segment": np.repeat([0, 1], n // 2),
        },
        {"spring_constant": K, "speed_approach": 8e-7, "probe_radius": R, "path": "hertz.txt"},
    )


def _fit(curve):
    from ehd_pipeline.analysis import indentation as ind
    from ehd_pipeline.analysis.stages import run_pipeline

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ind.fit_indentation(run_pipeline(curve), values={"radius": R})


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """A results file with one real Hertz fit of a synthetic curve."""
    curve = _hertz_curve()
    rec = _fit(curve).to_record(
        "fit-hertz",
        extra_settings={
            "model_choice": {
                "by": "default",
                "reason": "the compliance line is not a hard wall: the sample is indented",
            }
        },
    )
    path = tmp_path_factory.mktemp("single") / "single.h5"
    write_results(
        path,
        measurements=[curve],
        analyses=[rec],
        configuration={"experiment": "hertz", "run": "single"},
    )
    return read_results(path)


def _grid_arrays(nx, ny, size):
    step = size / np.array([nx, ny])
    x, y = np.meshgrid((np.arange(nx) + 0.5) * step[0], (np.arange(ny) + 0.5) * step[1])
    return {
        "x": (x - size / 2, "m"),
        "y": (y - size / 2, "m"),
        "index": (np.arange(nx * ny, dtype=float).reshape(ny, nx), ""),
    }


def _statuses(nx, ny, bad):
    s = np.zeros((ny, nx))
    for idx, name in bad.items():
        s.flat[idx] = STATUS_CODES.index(name)
    return s


def _stats(nx, ny, size, status):
    st = {
        "grid_shape_x": float(nx),
        "grid_shape_y": float(ny),
        "grid_size_x": size,
        "grid_size_y": size,
        "n_curves": float(nx * ny),
    }
    for k in np.unique(status).astype(int):
        st[f"count_{STATUS_CODES[k]}"] = float((status == k).sum())
    return st


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    """A results file with an indentation map (hertz) and a force-model map."""
    nx, ny, size = 4, 3, 2e-6
    bad = {3: "preprocessing_failed", 7: "singular_covariance", 11: "too_few_points"}
    status = _statuses(nx, ny, bad)
    rng = np.random.default_rng(2)
    E = np.exp(rng.normal(np.log(8e3), 0.5, (ny, nx)))
    E.flat[list(bad)] = np.nan
    zero = rng.normal(0, 2e-8, (ny, nx))
    examples = [2, 5, 9]
    arrays = {**_grid_arrays(nx, ny, size)}
    for k, j in enumerate(examples):
        fit = _fit(_hertz_curve(E.flat[j], seed=j))
        sep, force = fit.arrays["separation"][0], fit.arrays["force"][0]
        zero.flat[j] = fit.report.value("zero_offset")
        arrays[f"example_{k}_separation"] = (sep, "m")
        arrays[f"example_{k}_force"] = (force, "N")
        arrays[f"example_{k}_model_force"] = (fit.arrays["model_force"][0], "N")
    maxind = np.where(np.isfinite(E), 3e-7, np.nan)
    arrays.update(
        {
            "contact": (rng.normal(4e-7, 3e-8, (ny, nx)), "m"),
            "contact_stderr": (np.full((ny, nx), 1e-9), "m"),
            "status": (status, ""),
            "youngs_modulus": (E, "Pa"),
            "youngs_modulus_stderr": (0.02 * E, "Pa"),
            "zero_offset": (zero, "m"),
            "zero_offset_stderr": (np.full((ny, nx), 1e-9), "m"),
            "max_indentation": (maxind, "m"),
            "max_indentation_stderr": (np.full((ny, nx), np.nan), "m"),
        }
    )
    hertz = AnalysisRecord(
        "map-hertz",
        arrays=arrays,
        statistics=_stats(nx, ny, size, status),
        settings={
            "examples": examples,
            "free": ["youngs_modulus", "baseline_offset", "zero_offset", "contact_point"],
            "model": "hertz",
            "model_choice": {"by": "default", "curves": 12, "reason": "e.g. curve: compliant"},
            "status_codes": STATUS_CODES,
        },
        message=MESSAGE,
    )
    fstatus = _statuses(nx, ny, {0: "failed"})
    A = np.full((ny, nx), 1e-20)
    force_map = AnalysisRecord(
        "map-drainage+drag+dlvo",
        arrays={
            **_grid_arrays(nx, ny, size),
            "contact": (rng.normal(4e-7, 3e-8, (ny, nx)), "m"),
            "status": (fstatus, ""),
            "hamaker_constant": (A, "J"),
            "hamaker_constant_stderr": (0.1 * A, "J"),
        },
        statistics=_stats(nx, ny, size, fstatus),
        settings={"free": ["hamaker_constant"], "status_codes": STATUS_CODES},
        message="11 of 12 curves fitted",
    )
    path = tmp_path_factory.mktemp("maps") / "maps.h5"
    write_results(
        path,
        measurements=[_hertz_curve()],
        analyses=[hertz, force_map],
        configuration={"experiment": "hertz", "run": "map"},
    )
    return read_results(path)


def _draw(make):
    with matplotlib.rc_context(PDF_RC):
        fig = make()
        fig.canvas.draw()
    return fig


def _axes(fig, gid):
    return [ax for ax in fig.axes if ax.get_gid() == gid]


def _texts(fig):
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [t.get_text() for t in ax.texts] + [ax.get_title()]
    return out


def _outside(fig):
    """Axes (with labels, legends) or texts drawn beyond the page."""
    r = fig.canvas.get_renderer()
    page, bad = fig.bbox, []
    boxes = [(t.get_text()[:30], t.get_window_extent(r)) for t in fig.texts if t.get_text()]
    boxes += [(ax.get_title() or ax.get_gid() or "axes", ax.get_tightbbox(r)) for ax in fig.axes]
    for what, bb in boxes:
        if bb is not None and (
            bb.x0 < page.x0 - 1 or bb.x1 > page.x1 + 1 or bb.y0 < page.y0 - 1 or bb.y1 > page.y1 + 1
        ):
            bad.append(what)
    return bad


def test_the_synthetic_fit_finds_the_modulus(single):
    p = single.analyses["fit-hertz"].parameters["youngs_modulus"]
    assert abs(p.value - E_TRUE) < 0.05 * E_TRUE


def test_an_indentation_fit_has_its_own_page(single):
    titles = [t for t, _ in report_sections(single)]
    assert "indentation:fit-hertz" in titles
    assert not any(t.startswith(("ehd:", "fit:")) for t in titles)
    fig = _draw(lambda: indentation_fit_figure(single, "fit-hertz"))
    (ax,) = _axes(fig, "indentation")
    assert ax.get_xlabel().startswith("indentation [nm]") and ax.get_ylabel() == "force [nN]"
    labels = [h.get_label() for h in ax.get_legend().legend_handles]
    assert {"data fitted", "hertz model (fit)", "fitted range", "contact point"} <= set(labels)
    # the fitted range is shaded (an axvspan) and the contact point sits at indentation 0
    assert any(isinstance(p, (Polygon, Rectangle)) for p in ax.patches)
    (cp,) = [ln for ln in ax.lines if ln.get_label() == "contact point"]
    assert cp.get_xdata()[0] == 0
    # the model runs through the data near the contact
    (model,) = [ln for ln in ax.lines if ln.get_label() == "hertz model (fit)"]
    assert np.nanmax(model.get_ydata()) > 1.0  # nN
    (axr,) = _axes(fig, "residual")
    assert "sigma" in axr.get_ylabel() and len(axr.lines[0].get_xdata()) > 100
    text = "\n".join(_texts(fig))
    for needle in (
        "model: hertz",
        "E = ",
        "kPa",
        "contact point:",
        "max. indentation:",
        "model chosen by default: the compliance line",
        "notes: none",
    ):
        assert needle in text, needle
    assert not _outside(fig)


def test_the_indentation_map_page(maps):
    fig = _draw(lambda: map_figure(maps, "map-hertz"))
    (ax,) = _axes(fig, "youngs_modulus")
    (im,) = ax.images
    assert isinstance(im.norm, LogNorm)  # E on a log colour scale
    assert ax.get_aspect() == 1.0  # equal aspect over the grid's physical size
    assert ax.get_xlabel() == "x [um]" and ax.get_ylabel() == "y [um]"
    x0, x1, y0, y1 = im.get_extent()
    assert (x1 - x0, y1 - y0) == pytest.approx((2.0, 2.0))
    cbar = im.colorbar
    assert "kPa" in cbar.ax.get_ylabel() and "log" in cbar.ax.get_ylabel()
    (sx,) = _axes(fig, "status")
    assert sx.get_aspect() == 1.0
    legend = [t.get_text() for t in sx.get_legend().get_texts()]
    assert [s.split(" (")[0] for s in legend] == [
        "ok",
        "preprocessing_failed",
        "singular_covariance",
        "too_few_points",
    ]
    assert "ok (9)" in legend
    (hx,) = _axes(fig, "histogram")
    assert hx.get_xscale() == "log"
    assert "median" in hx.get_title() and "IQR" in hx.get_title()
    examples = [_axes(fig, f"example-{k}")[0] for k in range(3)]
    E = maps.analyses["map-hertz"].arrays["youngs_modulus"].values
    for k, (ex, j) in enumerate(zip(examples, (2, 5, 9))):
        labels = {ln.get_label() for ln in ex.lines}
        assert {"data", "hertz model"} <= labels
        assert ex.get_xlabel() == "indentation [nm]" and ex.get_ylabel() == "force [nN]"
        title = ex.get_title()
        assert f"curve {j}, grid ({j % 4}, {j // 4})" in title
        assert f"E = {E.flat[j] / 1e3:.3g} kPa" in title
    text = "\n".join(_texts(fig))
    assert "..." not in text
    # the whole message is there, wrapped (the last words of it included)
    assert " ".join(text.split()).count("40 needed.") == 2
    assert not _outside(fig)


def test_a_force_model_map_page_has_equal_aspect_and_a_status_map(maps):
    fig = _draw(lambda: map_figure(maps, "map-drainage+drag+dlvo"))
    images = [ax for ax in fig.axes if ax.images]
    assert len(images) == 3  # contact, hamaker_constant, status
    assert all(ax.get_aspect() == 1.0 for ax in images)
    (sx,) = _axes(fig, "status")
    assert [t.get_text() for t in sx.get_legend().get_texts()] == ["ok (11)", "failed (1)"]
    assert not _outside(fig)


def test_the_reports_are_written(single, maps, tmp_path):
    out = build_report(maps, tmp_path / "maps.pdf")
    assert out.sections[-2:] == ("map:map-hertz", "map:map-drainage+drag+dlvo")
    out = build_report(single, tmp_path / "single.pdf")
    assert out.sections[-1] == "indentation:fit-hertz" and out.path.stat().st_size > 0


# ----------------------------------------------------------------------------- shared data
def _ehd_fit(argv):
    from ehd_pipeline.cli import main

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["fit", *argv]) == 0


def test_the_pages_of_a_real_single_curve_fit(shared_afm, tmp_path):
    src = shared_afm("fmt-jpk-fd_spot3-0192.jpk-force")
    _ehd_fit([str(src), "--radius", "1e-5", "-o", str(tmp_path / "r.h5")])
    res = read_results(tmp_path / "r.h5")
    (name,) = [n for n in res.analyses if n.startswith("fit-hertz")]
    assert f"indentation:{name}" in [t for t, _ in report_sections(res)]
    fig = _draw(lambda: indentation_fit_figure(res, name))
    e = res.analyses[name].parameters["youngs_modulus"].value
    assert 1.38e4 < e < 1.5e4  # nanite: 14739 Pa (uniform weights)
    assert f"E = {int(e / 1e3)}." in "\n".join(_texts(fig))  # in kPa
    assert not _outside(fig)


@pytest.mark.slow
def test_the_page_of_a_real_force_volume_map(shared_afm, tmp_path):
    src = shared_afm("20200903_Egel2.0_00023.spm")
    _ehd_fit([str(src), "--radius", "5e-6", "--map", "-o", str(tmp_path / "m.h5")])
    res = read_results(tmp_path / "m.h5")
    (name,) = [n for n in res.analyses if n.startswith("map-hertz")]
    fig = _draw(lambda: map_figure(res, name))
    (ax,) = _axes(fig, "youngs_modulus")
    assert isinstance(ax.images[0].norm, LogNorm) and ax.get_aspect() == 1.0
    assert _axes(fig, "status")[0].get_legend() is not None
    assert all(_axes(fig, f"example-{k}")[0].lines for k in range(3))
    assert not _outside(fig)


def test_a_map_without_any_fitted_curve_still_has_its_page(tmp_path):
    """Every curve failed: no E, no examples; the page says so instead of failing."""
    nx, ny, size = 3, 2, 1e-6
    status = np.full((ny, nx), float(STATUS_CODES.index("no_indentation")))
    nan = np.full((ny, nx), np.nan)
    rec = AnalysisRecord(
        "map-hertz",
        arrays={
            **_grid_arrays(nx, ny, size),
            "contact": (nan, "m"),
            "status": (status, ""),
            "youngs_modulus": (nan, "Pa"),
            "max_indentation": (nan, "m"),
        },
        statistics=_stats(nx, ny, size, status),
        settings={"model": "hertz", "status_codes": STATUS_CODES, "examples": []},
        status="failed",
        message="0 of 6 curves fitted",
    )
    path = write_results(
        tmp_path / "none.h5",
        measurements=[_hertz_curve()],
        analyses=[rec],
        configuration={"experiment": "hertz", "run": "none"},
    )
    fig = _draw(lambda: map_figure(read_results(path), "map-hertz"))
    assert "no fitted E" in _texts(fig)
    (sx,) = _axes(fig, "status")
    assert [t.get_text() for t in sx.get_legend().get_texts()] == ["no_indentation (6)"]
    assert not _outside(fig)
