"""The main job: counts and CPU/wall time of a forced rerun of the workflow on raw_examples/.

Runs ``snakemake -j 2 --forceall`` in the repository root (the README's first command,
forced: every job reruns; it rewrites ``results/``, ``reports/experiments/`` and
``logs/``), counts experiments, runs and jobs from Snakemake's own job table, and takes
the CPU time (user + system) of Snakemake and every job it waited for from the
kernel's child-process accounting. Then the import cost every job pays before it works:
the CPU time of a fresh interpreter importing what each kind of job imports (median of
``--repeat`` processes). Writes ``reports/main_job.md``.

    python benchmarks/main_job.py [--repeat 5] [--jobs 2] [--skip-workflow]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _provenance import ROOT, save_report

#: What each kind of job imports before it does anything (the modules its command uses).
IMPORTS = {
    "python -c pass (interpreter alone)": "pass",
    "analyse (ehd run: loaders, workflow, fits)": "import ehd_pipeline.workflow.run, ehd_pipeline.analysis.decouple, "
    "ehd_pipeline.analysis.ehd_fit, ehd_pipeline.io; ehd_pipeline.io.formats()",
    "report (ehd report: results file, matplotlib, PDF backend)": "import ehd_pipeline.report.pdf, matplotlib.backends.backend_pdf",
    "summary (ehd summary: pandas, matplotlib)": "import ehd_pipeline.workflow.summary, ehd_pipeline.report.pdf",
}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (
        os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""
    )
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def import_cost(code: str, repeat: int) -> tuple[float, float]:
    """(median, min) CPU seconds of ``python -c code`` in fresh processes."""
    times = []
    for _ in range(repeat):
        c0 = _children_cpu()
        subprocess.run([sys.executable, "-c", code], check=True, env=_env(), cwd=ROOT)
        times.append(_children_cpu() - c0)
    return statistics.median(times), min(times)


def job_table(log: str) -> dict[str, int]:
    """Snakemake's 'Job stats' table (rule -> count) from its output."""
    out = {}
    m = re.search(r"Job stats:\s*\n\s*job\s+count\s*\n[-\s]+\n(.*?)\n\s*\n", log, re.S)
    if m:
        for line in m.group(1).splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[1].isdigit():
                out[parts[0]] = int(parts[1])
    return out


def run_workflow(jobs: int) -> dict:
    snakemake = Path(sys.executable).with_name("snakemake")
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(
        [str(snakemake), "-j", str(jobs), "--forceall"],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
    )
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    log = proc.stdout + proc.stderr
    return {
        "rc": proc.returncode,
        "wall": wall,
        "cpu": cpu,
        "jobs": job_table(log),
        "done": re.findall(r"(\d+) of (\d+) steps \(100%\) done", log),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="processes per import measurement")
    ap.add_argument("--jobs", type=int, default=2, help="snakemake -j")
    ap.add_argument("--skip-workflow", action="store_true", help="import costs only")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from ehd_pipeline.workflow import discover_experiments, load_experiment

    folders = discover_experiments(ROOT / "raw_examples")
    n_runs = sum(len(load_experiment(f, root=ROOT / "raw_examples").runs) for f in folders)
    lines = ["# Main job: counts, run time and import cost", ""]
    lines += [
        f"raw_examples/: {len(folders)} experiments "
        f"({', '.join(f.name for f in folders)}), {n_runs} runs.",
        "",
    ]
    if not args.skip_workflow:
        w = run_workflow(args.jobs)
        jobs = {k: v for k, v in w["jobs"].items() if k != "total"}
        lines += [
            f"`snakemake -j {args.jobs} --forceall` (every job reruns): exit status "
            f"{w['rc']}, {sum(jobs.values())} jobs ("
            + ", ".join(f"{k} {v}" for k, v in jobs.items())
            + ").",
            "",
            "| quantity | value |",
            "|---|---:|",
            f"| CPU time, Snakemake and all its jobs (user + system) [s] | {w['cpu']:.0f} |",
            f"| wall time [s] | {w['wall']:.0f} |",
            "",
            "The wall time depends on what else the machine runs (see the load average "
            "above); the CPU time is the cost of the job.",
            "",
        ]
    lines += [
        f"Import cost: CPU time of a fresh `python -c` importing what each kind of job "
        f"imports before it works ({args.repeat} processes, median and minimum).",
        "",
        "| job kind | CPU median [s] | CPU min [s] |",
        "|---|---:|---:|",
    ]
    for label, code in IMPORTS.items():
        med, lo = import_cost(code, args.repeat)
        lines.append(f"| {label} | {med:.2f} | {lo:.2f} |")
    path = save_report(ROOT / "reports" / "main_job.md", lines)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
