"""The Snakefile on a real (one-node) SLURM cluster, through profiles/slurm, equals the local run.

The cluster is started here from Debian's packages ``slurm-wlm`` and ``munge``
(installed with apt-get when missing and the test runs as root, as CI does):
munged, slurmctld and slurmd on this host, one partition ``standard`` (the name
profiles/slurm uses), no accounting database. The executor is
``snakemake-executor-plugin-slurm`` (from PyPI) with job states from ``squeue``
(``sacct`` needs slurmdbd, which a single node lacks; the profile says so).

The SLURM jobs run ``srun`` inside their allocation, and the plugin's job step
clears every ``SLURM_*`` variable (``SLURM_CONF`` included), so the
configuration must sit at the compiled-in default ``/etc/slurm/slurm.conf``: the
test writes it there only if no configuration exists (or it is one of its own,
marked by its first line), and removes it afterwards. Elsewhere it skips,
saying why.

Workload: two experiments of raw_examples/ (the dynamic SFA film and the rigid
AFM example's slowest run), once with ``snakemake -j 2`` and once with
``snakemake --profile profiles/slurm``; every results file must hold the same
measurements, parameters and arrays.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ehd_pipeline.io.results import read_results

REPO = Path(__file__).resolve().parents[2]
CONF = Path("/etc/slurm/slurm.conf")
MARKER = "# ehd_pipeline test cluster (tests/workflow/test_slurm.py)"

pytestmark = pytest.mark.slow


def _have(*names):
    return all(shutil.which(n) for n in names)


def _run(cmd, timeout=120, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def _install():
    if _have("slurmctld", "slurmd", "munged", "sbatch", "squeue"):
        return None
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        return (
            "SLURM (slurm-wlm, munge) is not installed and this is not a root session "
            "with apt-get to install it"
        )
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    p = _run(["apt-get", "install", "-y", "-q", "slurm-wlm", "munge"], timeout=900, env=env)
    if p.returncode != 0:
        _run(["apt-get", "update", "-q"], timeout=600, env=env)
        p = _run(["apt-get", "install", "-y", "-q", "slurm-wlm", "munge"], timeout=900, env=env)
    if p.returncode != 0:
        return f"apt-get install slurm-wlm munge failed: {p.stderr[-500:]}"
    return None


def _config(host: str, state: Path) -> str:
    return "\n".join(
        [
            MARKER,
            "ClusterName=ehdtest",
            f"SlurmctldHost={host}",
            "SlurmctldPort=16817",
            "SlurmdPort=16818",
            "AuthType=auth/munge",
            "CredType=cred/munge",
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/none",
            "ReturnToService=2",
            "SlurmUser=root",
            "SlurmdUser=root",
            f"SlurmctldPidFile={state}/slurmctld.pid",
            f"SlurmdPidFile={state}/slurmd.pid",
            f"SlurmdSpoolDir={state}/spool",
            f"StateSaveLocation={state}/ctld",
            f"SlurmctldLogFile={state}/slurmctld.log",
            f"SlurmdLogFile={state}/slurmd.log",
            "SchedulerType=sched/backfill",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core",
            "AccountingStorageType=accounting_storage/none",
            "JobAcctGatherType=jobacct_gather/none",
            "JobCompType=jobcomp/none",
            "MinJobAge=600",
            "MpiDefault=none",
            f"NodeName={host} CPUs={os.cpu_count() or 1} RealMemory=2000 State=UNKNOWN",
            f"PartitionName=standard Nodes={host} Default=YES MaxTime=INFINITE State=UP",
            "",
        ]
    )


def _munge_running() -> bool:
    if not _have("munge", "unmunge"):
        return False
    p = subprocess.run("munge -n | unmunge", shell=True, capture_output=True, timeout=30)
    return p.returncode == 0


@pytest.fixture(scope="module")
def slurm_cluster(tmp_path_factory):
    why = _install()
    if why:
        pytest.skip(why)
    if os.geteuid() != 0:
        pytest.skip("starting slurmctld/slurmd needs root (they run as SlurmUser=root here)")
    if CONF.exists() and not CONF.read_text(errors="replace").startswith(MARKER):
        pytest.skip(f"{CONF} exists and is not this test's: not touching a real SLURM setup")
    if _run(["pgrep", "-x", "slurmctld"]).returncode == 0 and not CONF.exists():
        pytest.skip("a slurmctld is already running with another configuration")
    state = tmp_path_factory.mktemp("slurm")
    for sub in ("spool", "ctld"):
        (state / sub).mkdir()
    host = socket.gethostname().split(".")[0]
    CONF.parent.mkdir(parents=True, exist_ok=True)
    CONF.write_text(_config(host, state))
    started = []
    try:
        if not _munge_running():
            Path("/run/munge").mkdir(parents=True, exist_ok=True)
            shutil.chown("/run/munge", "munge", "munge")
            if not Path("/etc/munge/munge.key").exists():
                _run(["mungekey", "--create"])
                shutil.chown("/etc/munge/munge.key", "munge", "munge")
            p = _run(["munged", "--force"])
            assert _munge_running(), f"munged did not start: {p.stderr}"
        for daemon in ("slurmctld", "slurmd"):
            p = _run([daemon])
            assert p.returncode == 0, f"{daemon} did not start: {p.stderr}"
            started.append(state / f"{daemon}.pid")
        deadline = time.time() + 60
        while time.time() < deadline:
            p = _run(["sinfo", "-h", "-o", "%T"])
            if p.returncode == 0 and p.stdout.strip() in ("idle", "mixed", "allocated"):
                break
            time.sleep(1)
        else:
            pytest.fail(
                f"the SLURM node did not become idle: {p.stdout} {p.stderr}; "
                f"{(state / 'slurmctld.log').read_text()[-1000:]}"
            )
        yield host
    finally:
        for pid_file in started:
            try:
                os.kill(int(pid_file.read_text().strip()), 15)
            except (OSError, ValueError):
                pass
        time.sleep(1)
        if CONF.exists() and CONF.read_text(errors="replace").startswith(MARKER):
            CONF.unlink()


def _workspace(dst: Path) -> Path:
    shutil.copy(REPO / "Snakefile", dst / "Snakefile")
    shutil.copytree(REPO / "config", dst / "config")
    shutil.copytree(REPO / "profiles", dst / "profiles")
    ex = dst / "ex"
    shutil.copytree(REPO / "raw_examples" / "sfa_dynamic_soft_film", ex / "dynamic")
    rigid = REPO / "raw_examples" / "afm_rigid_electrolyte"
    (ex / "rigid").mkdir(parents=True)
    doc = yaml.safe_load((rigid / "experiment.yaml").read_text())
    doc["runs"] = {"slowest": doc["runs"]["slowest"]}
    for f in doc["runs"]["slowest"]["files"]:
        shutil.copy(rigid / f, ex / "rigid" / f)
    (ex / "rigid" / "experiment.yaml").write_text(yaml.safe_dump(doc))
    return ex


def _snakemake(cwd, *args, timeout=1200):
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    return subprocess.run(
        [sys.executable, "-m", "snakemake", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def test_cluster_run_equals_local_run(slurm_cluster, tmp_path):
    _workspace(tmp_path)
    common = ["--config", "root=ex"]
    local = _snakemake(
        tmp_path,
        "-j",
        "2",
        *common,
        "results=results/local",
        "reports=reports/local",
        "logs=logs/local",
    )
    assert local.returncode == 0, local.stderr[-3000:]
    cluster = _snakemake(
        tmp_path,
        "--profile",
        "profiles/slurm",
        *common,
        "results=results/slurm",
        "reports=reports/slurm",
        "logs=logs/slurm",
    )
    assert cluster.returncode == 0, cluster.stderr[-3000:]
    # the jobs really went through SLURM
    assert "SLURM jobid" in cluster.stderr + cluster.stdout
    a = sorted(
        p.relative_to(tmp_path / "results" / "local")
        for p in (tmp_path / "results" / "local").rglob("*.h5")
    )
    b = sorted(
        p.relative_to(tmp_path / "results" / "slurm")
        for p in (tmp_path / "results" / "slurm").rglob("*.h5")
    )
    assert a == b and len(a) == 2
    for rel in a:
        ra = read_results(tmp_path / "results" / "local" / rel)
        rb = read_results(tmp_path / "results" / "slurm" / rel)
        assert ra.configuration_sha256 == rb.configuration_sha256
        assert list(ra.analyses) == list(rb.analyses)
        for name, rec in ra.analyses.items():
            other = rb.analyses[name]
            assert rec.status == other.status, name
            for p, est in rec.parameters.items():
                np.testing.assert_allclose(
                    other.parameters[p].value, est.value, rtol=1e-9, err_msg=f"{rel}: {name}/{p}"
                )
            for k, arr in rec.arrays.items():
                np.testing.assert_allclose(
                    other.arrays[k].values,
                    arr.values,
                    rtol=1e-9,
                    equal_nan=True,
                    err_msg=f"{rel}: {name}/{k}",
                )
    for rel in ("dynamic/runs/oscillation_50Hz.pdf", "rigid/runs/slowest.pdf"):
        assert (tmp_path / "reports" / "slurm" / rel).stat().st_size > 10_000
