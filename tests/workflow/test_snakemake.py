"""The real Snakefile on a tiny copy of raw_examples: outputs, no-op re-run, --keep-going."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml

from ehd_pipeline.io.results import read_results

REPO = Path(__file__).resolve().parents[2]
RIGID = REPO / "raw_examples" / "afm_rigid_electrolyte"
TRUTH = json.loads((RIGID / "truth.json").read_text())

pytestmark = pytest.mark.slow


def _experiment(dst: Path, runs: dict):
    dst.mkdir(parents=True)
    doc = yaml.safe_load((RIGID / "experiment.yaml").read_text())
    doc["runs"] = {name: {"files": files} for name, files in runs.items()}
    for files in runs.values():
        for f in files:
            shutil.copy(RIGID / f, dst / f)
    (dst / "experiment.yaml").write_text(yaml.safe_dump(doc))


def _pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type\s*/Page[^s]", pdf))


def _text(pdf: bytes) -> str:
    out = []
    for m in re.finditer(rb"stream\r?\n(.*?)\r?\nendstream", pdf, re.S):
        try:
            out.append(zlib.decompress(m.group(1)).decode("latin-1"))
        except zlib.error:
            pass
    return "".join(out)


def _snakemake(cwd: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "snakemake", "-j", "2", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_workflow_end_to_end(tmp_path):
    shutil.copy(REPO / "Snakefile", tmp_path / "Snakefile")
    shutil.copytree(REPO / "config", tmp_path / "config")
    root = tmp_path / "examples"
    _experiment(
        root / "rigid", {"slow": ["silica_v00500nm_s.txt"], "fast": ["silica_v30000nm_s.txt"]}
    )
    _experiment(
        root / "group" / "other", {"pair": ["silica_v08000nm_s.txt", "silica_v30000nm_s.txt"]}
    )
    shutil.copytree(REPO / "raw_examples" / "sfa_soft_layer_oil", root / "sfa")
    broken = root / "rigid" / "silica_v30000nm_s.txt"
    good = broken.read_bytes()
    broken.write_bytes(good[:3000] + b"\n1.0, not-a-number, 2.0, approach\n")

    # 1. a broken file fails only its run; with --keep-going everything else completes
    p = _snakemake(tmp_path, "--config", f"root={root}", "--keep-going")
    assert p.returncode != 0
    res_dir, rep_dir = tmp_path / "results", tmp_path / "reports" / "experiments"
    assert (res_dir / "rigid" / "runs" / "slow.h5").is_file()
    assert (rep_dir / "rigid" / "runs" / "slow.pdf").is_file()
    assert (res_dir / "group" / "other" / "runs" / "pair.h5").is_file()
    assert (res_dir / "group" / "other" / "summary.csv").is_file()
    assert (rep_dir / "group" / "other" / "summary.pdf").is_file()
    assert not (res_dir / "rigid" / "runs" / "fast.h5").exists()  # no half-written output
    assert not list(res_dir.rglob("*.tmp")) and not list(res_dir.rglob(".*.h5*"))
    assert not (res_dir / "rigid" / "summary.csv").exists()  # needs the failed run
    log = (tmp_path / "logs" / "rigid" / "fast.analyse.log").read_text()
    assert "ehd run: error:" in log and "silica_v30000nm_s.txt" in log
    assert "Traceback" not in log
    assert "fast.analyse.log" in p.stdout + p.stderr  # snakemake points at the log

    # the outputs: fitted parameters near the generator's truth (two velocities decouple
    # drainage from DLVO), reports that open
    res = read_results(res_dir / "group" / "other" / "runs" / "pair.h5")
    fit = res.analyses["fit-drainage+drag+dlvo"]
    assert fit.status == "success", fit.message
    psi, a = fit.parameters["surface_potential_1"], fit.parameters["hamaker_constant"]
    assert abs(psi.value - TRUTH["surface_potential_1"]) < max(3 * psi.stderr, 0.002)
    assert abs(a.value - TRUTH["hamaker_constant"]) < 0.5 * TRUTH["hamaker_constant"]
    assert res.configuration["experiment"] == "group/other"
    pdf = (rep_dir / "rigid" / "runs" / "slow.pdf").read_bytes()
    assert pdf.startswith(b"%PDF") and pdf.rstrip().endswith(b"%%EOF")
    assert _pages(pdf) == 6 and "hamaker_constant" in _text(pdf)
    # the SFA experiment went through too: profiles fitted (whatever the fit's status, the
    # report shows it), report with the profile pages, summary row
    sfa = read_results(res_dir / "sfa" / "runs" / "approach.h5")
    assert "youngs_modulus" in sfa.analyses["fit-ehd"].parameters
    # ... and recover the generator's modulus and layer thickness within 3 standard errors
    sfa_truth = json.loads(
        (REPO / "raw_examples" / "sfa_soft_layer_oil" / "truth.json").read_text()
    )
    sfa_fit = sfa.analyses["fit-ehd"]
    assert sfa_fit.status == "success", sfa_fit.message
    for name in ("youngs_modulus", "layer_thickness"):
        p_ = sfa_fit.parameters[name]
        assert p_.stderr and abs(p_.value - sfa_truth[name]) <= 3 * p_.stderr, (name, p_)
    sfa_pdf = (rep_dir / "sfa" / "runs" / "approach.pdf").read_bytes()
    assert _pages(sfa_pdf) == 3
    assert "youngs_modulus" in _text(sfa_pdf) and sfa.analyses["fit-ehd"].status in _text(sfa_pdf)
    assert "youngs_modulus [Pa]" in (res_dir / "sfa" / "summary.csv").read_text()

    # 2. repaired: only the missing work runs
    broken.write_bytes(good)
    p = _snakemake(tmp_path, "--config", f"root={root}")
    assert p.returncode == 0, p.stderr[-3000:]
    jobs = sorted(re.findall(r"^Job \d+: (.+)$", p.stdout + p.stderr, re.M))
    assert jobs == [
        "PDF report of run fast of rigid",  # only the missing work
        "load -> preprocess -> fit: run fast of rigid",
        "summary table of experiment rigid",
    ]
    assert (res_dir / "rigid" / "summary.csv").is_file()
    assert (rep_dir / "rigid" / "runs" / "fast.pdf").is_file()
    text = (res_dir / "rigid" / "summary.csv").read_text()
    assert text.count("\n") == 3 and "hamaker_constant [J]" in text

    # 3. a second invocation has nothing to do
    p = _snakemake(tmp_path, "--config", f"root={root}", "-n")
    assert p.returncode == 0
    assert "Nothing to be done" in p.stdout + p.stderr


def test_a_broken_experiment_yaml_does_not_stop_the_others(tmp_path):
    """Latin-1 bytes, 5000 nested brackets or an alias: reported, and the good experiment runs."""
    shutil.copy(REPO / "Snakefile", tmp_path / "Snakefile")
    shutil.copytree(REPO / "config", tmp_path / "config")
    root = tmp_path / "examples"
    _experiment(root / "good", {"slow": ["silica_v00500nm_s.txt"]})
    for name, body in {
        "latin1": "name: caf\xe9\n".encode("latin-1"),
        "deep": b"[" * 5000 + b"]" * 5000,
        "alias": b"a: &x [1]\nb: *x\n",
    }.items():
        (root / name).mkdir()
        (root / name / "experiment.yaml").write_bytes(body)
    p = _snakemake(tmp_path, "--config", f"root={root}", "-n")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    for name, why in {"latin1": "byte 0xe9", "deep": "nested deeper", "alias": "alias"}.items():
        assert re.search(rf"{name}.*skipped.*{why}", p.stderr), p.stderr[-2000:]
    assert "good/runs/slow.h5" in p.stdout + p.stderr


def _workdir(tmp_path: Path) -> Path:
    shutil.copy(REPO / "Snakefile", tmp_path / "Snakefile")
    shutil.copytree(REPO / "config", tmp_path / "config")
    shutil.copytree(REPO / "profiles", tmp_path / "profiles")
    return tmp_path


def test_killed_workflow_resumes_with_a_plain_rerun(tmp_path):
    """SIGKILL mid-run, then `snakemake -j 2` as the README says; a deleted result is remade."""
    import os
    import signal
    import socket
    import time

    work = _workdir(tmp_path)
    root = work / "examples"
    _experiment(
        root / "rigid", {"slow": ["silica_v00500nm_s.txt"], "fast": ["silica_v30000nm_s.txt"]}
    )
    runs = work / "results" / "rigid" / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "snakemake", "-j", "1", "--config", f"root={root}"],
        cwd=work,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not list(runs.glob("*.h5")) and time.monotonic() < deadline:
            if proc.poll() is not None:
                pytest.fail("the workflow ended before it could be killed")
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert list((work / ".snakemake" / "locks").iterdir())  # the killed run's lock
    # a killed write's temporary file, as SIGKILL leaves one
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = runs / f".fast.h5.{socket.gethostname()}.{dead.pid}.0badc0de.tmp"
    stale.write_bytes(b"partial")

    p = _snakemake(work, "--config", f"root={root}")  # the one documented command
    assert p.returncode == 0, p.stderr[-3000:]
    assert "removed its stale lock" in p.stderr
    for r in ("slow", "fast"):
        assert read_results(runs / f"{r}.h5").measurements
        assert (work / "reports" / "experiments" / "rigid" / "runs" / f"{r}.pdf").is_file()
    assert not stale.exists() and not list(runs.glob(".*.tmp"))

    # a deleted run result whose report still exists is made again (and its report)
    report = work / "reports" / "experiments" / "rigid" / "runs" / "fast.pdf"
    before = report.stat().st_mtime_ns
    (runs / "fast.h5").unlink()
    p = _snakemake(work, "--config", f"root={root}")
    assert p.returncode == 0, p.stderr[-3000:]
    assert (runs / "fast.h5").is_file() and report.stat().st_mtime_ns > before
    p = _snakemake(work, "--config", f"root={root}", "-n")
    assert "Nothing to be done" in p.stdout + p.stderr
