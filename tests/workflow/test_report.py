"""Per-run PDF reports: only the sections a run has, readable pages, searchable text."""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from ehd_pipeline.errors import ResultsFileError
from ehd_pipeline.io.results import AnalysisRecord, read_results, write_results
from ehd_pipeline.report.pdf import build_report, report_sections, summary_pdf
from ehd_pipeline.workflow import run_analysis
from ehd_pipeline.workflow.summary import summarise

REPO = Path(__file__).resolve().parents[2]
RAW = REPO / "raw_examples"


def pdf_pages(path: Path) -> int:
    return len(re.findall(rb"/Type\s*/Page[^s]", path.read_bytes()))


def pdf_text(path: Path) -> str:
    data = path.read_bytes()
    out = []
    for m in re.finditer(rb"stream\r?\n(.*?)\r?\nendstream", data, re.S):
        try:
            out.append(zlib.decompress(m.group(1)).decode("latin-1"))
        except zlib.error:
            pass
    return "".join(out)


def assert_not_blank(png: Path):
    img = mpimg.imread(png)
    gray = img[..., :3].mean(axis=2)
    inked = np.mean(gray < 0.9)  # fraction of non-white pixels
    assert 0.005 < inked < 0.9, f"{png.name}: {inked:.3%} of the page is inked"


@pytest.fixture(scope="module")
def afm_results(tmp_path_factory):
    d = tmp_path_factory.mktemp("afm")
    return run_analysis(RAW / "afm_rigid_electrolyte", "slowest", d / "slowest.h5").path


@pytest.fixture(scope="module")
def sfa_results(tmp_path_factory):
    d = tmp_path_factory.mktemp("sfa")
    return run_analysis(RAW / "sfa_soft_layer_oil", "approach", d / "approach.h5").path


@pytest.mark.slow
def test_afm_report_has_the_afm_sections(afm_results, tmp_path):
    out = build_report(afm_results, tmp_path / "r.pdf", png_dir=tmp_path / "png")
    assert out.sections == (
        "overview",
        "curves",
        "contact",
        "fit:fit-drainage+drag+dlvo",
        "components:fit-drainage+drag+dlvo",
        "conservative:fit-drainage+drag+dlvo",
    )
    assert pdf_pages(out.path) == len(out.sections)
    text = pdf_text(out.path)
    for word in (
        "hamaker_constant",
        "surface_potential_1",
        "drag_coefficient",
        "sha256",
        "silica_v00500nm_s.txt",
        "constant_compliance",
    ):
        assert word in text
    sha = read_results(afm_results).configuration_sha256
    assert sha in text
    assert len(out.pngs) == len(out.sections)
    for png in out.pngs:
        assert_not_blank(png)


@pytest.mark.slow
def test_sfa_report_has_the_sfa_sections(sfa_results, tmp_path):
    out = build_report(sfa_results, tmp_path / "s.pdf", png_dir=tmp_path / "png")
    assert out.sections == ("overview", "profiles:fit-ehd", "central_gap:fit-ehd")
    assert pdf_pages(out.path) == 3
    text = pdf_text(out.path)
    assert "youngs_modulus" in text and "rigid wall" in text
    for png in out.pngs:
        assert_not_blank(png)


def test_long_parameter_tables_continue_on_the_next_page(afm_results, tmp_path):
    res = read_results(afm_results)
    fit = res.analyses["fit-drainage+drag+dlvo"]
    many = [
        AnalysisRecord(
            f"fit-copy{i}",
            parameters=fit.parameters,
            status=fit.status,
            message=fit.message,
            measurements=fit.measurements,
        )
        for i in range(4)
    ]
    path = write_results(
        tmp_path / "many.h5",
        measurements=res.measurements,
        analyses=many,
        configuration=res.configuration,
    )
    out = build_report(path, tmp_path / "many.pdf")
    assert out.sections[0] == "overview" and out.sections[1].startswith("parameters-")
    assert pdf_pages(out.path) == len(out.sections)
    text = pdf_text(out.path)
    assert all(f"fit-copy{i}" in text for i in range(4))


@pytest.mark.slow
def test_a_run_without_fits_gets_no_fit_pages(afm_results, tmp_path):
    res = read_results(afm_results)
    unavailable = AnalysisRecord(
        "fit-ehd", status="unavailable", message="the EHD fit is not available"
    )
    path = write_results(
        tmp_path / "nofit.h5",
        measurements=res.measurements,
        analyses=[res.analyses["preprocess-0"], unavailable],
        configuration=res.configuration,
    )
    sections = [t for t, _ in report_sections(read_results(path))]
    assert sections == ["overview", "curves", "contact"]
    out = build_report(path, tmp_path / "nofit.pdf")
    assert "unavailable" in pdf_text(out.path)


@pytest.mark.slow
def test_summary_pdf(afm_results, sfa_results, tmp_path):
    df = summarise([afm_results, sfa_results])
    assert set(df["experiment"]) == {"afm_rigid_electrolyte", "sfa_soft_layer_oil"}
    out = summary_pdf(df, tmp_path / "summary.pdf", png_dir=tmp_path / "png")
    assert pdf_pages(out.path) == len(out.sections) >= 1
    assert "youngs_modulus" in pdf_text(out.path)
    for png in out.pngs:
        assert_not_blank(png)


def test_report_does_not_replace_on_failure(afm_results, tmp_path):
    target = tmp_path / "r.pdf"
    target.write_bytes(b"old")
    with pytest.raises(ResultsFileError, match="missing.h5"):
        build_report(tmp_path / "missing.h5", target)
    assert target.read_bytes() == b"old"
