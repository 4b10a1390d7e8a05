"""Map fits: the shared 256-curve Bruker force volume, curve by curve (writes reports/map_fit.md).

Measures, on ``../shared/data/afm/20200903_Egel2.0_00023.spm`` (16 x 16 grid,
a hydrogel indented by a colloid probe):

* loading the file;
* preprocessing and the contact point of every curve (one process);
* the whole map run (preprocessing, contact, a drainage+drag+dlvo fit per
  curve with the map defaults: 300 evaluations and 30 s per curve at most) in
  ``--processes`` worker processes, with the status counts; process CPU time
  of the parent and its children, wall time and the peak resident memory.

Target (issue): contact points and fits of the 256 curves in <= 30 s on 2 cores.
The drainage+DLVO model does not describe an indentation curve, so most fits end
at their evaluation cap: the time measured is that of honest failures, which is
what a map of real data costs. Run: ``python benchmarks/map_fit.py [--processes 2]``.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from _provenance import ROOT, write_report

REPORT = ROOT / "reports" / "map_fit.md"
FV = ROOT.parent / "shared" / "data" / "afm" / "20200903_Egel2.0_00023.spm"


def _cpu():
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args(argv)
    import warnings

    import yaml

    import ehd_pipeline as ehd
    from ehd_pipeline.workflow import _afm, load_experiment
    from ehd_pipeline.workflow._map import STATUS_CODES, analyse_map

    warnings.simplefilter("ignore")
    t0, c0 = time.perf_counter(), _cpu()
    curves = ehd.load(FV)
    t_load, c_load = time.perf_counter() - t0, _cpu() - c0
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d) / "fv"
        folder.mkdir()
        (folder / FV.name).symlink_to(FV)
        doc = {
            "instrument": "afm",
            "probe": {"radius": 5e-6},
            "fluid": {"viscosity": 8.9e-4, "temperature": 298.15},
            "wall": {"model": "rigid"},
            "analysis": {"map_processes": args.processes},
            "runs": {"map": {"files": [FV.name]}},
        }
        (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
        exp = load_experiment(folder)
        run = exp.run("map")
        t0, c0 = time.perf_counter(), _cpu()
        records, _ = _afm._preprocess(exp, run, curves, lambda line: None)
        t_pre, c_pre = time.perf_counter() - t0, _cpu() - c0
        ok_pre = sum(r.status == "success" for r in records)
        t0, c0 = time.perf_counter(), _cpu()
        (rec,) = analyse_map(exp, run, curves, _afm.models_of(run.analysis), lambda line: None)
        t_map, c_map = time.perf_counter() - t0, _cpu() - c0
    rss = (
        max(
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
            resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
        )
        / 1024
    )
    counts = ", ".join(
        f"{c} {int(rec.statistics[f'count_{c}'])}"
        for c in STATUS_CODES
        if f"count_{c}" in rec.statistics
    )
    met = "met" if t_pre + t_map <= 30 else "not met"
    lines = [
        f"File: `{FV.name}` ({len(curves)} curves, grid "
        f"{int(rec.statistics['grid_shape_x'])} x {int(rec.statistics['grid_shape_y'])}).",
        "",
        "| step | wall [s] | CPU [s] (parent + workers) |",
        "|---|---|---|",
        f"| load | {t_load:.2f} | {c_load:.2f} |",
        f"| preprocessing + contact, 1 process ({ok_pre} of {len(curves)} curves) | "
        f"{t_pre:.2f} | {c_pre:.2f} |",
        f"| map run (preprocessing, contact, fit {rec.name[4:]}), {args.processes} processes "
        f"| {t_map:.2f} | {c_map:.2f} |",
        "",
        f"Statuses of the map fit: {counts}. Peak resident memory of one process: {rss:.0f} MB.",
        "",
        f"Target: contact points and fits of the 256 curves in <= 30 s on 2 cores: {met} "
        f"({t_pre + t_map:.1f} s wall for contact-only plus the full map run; the contact "
        f"points alone take {t_pre:.1f} s).",
        "",
        "Not measured here: the issue's synthetic 128 x 128 QI map in <= 2 GB (the loaders "
        "return a file's curves at once; the map is held in memory while it is fitted, "
        "about 8 bytes x 4 columns x points per curve x curves).",
    ]
    write_report(REPORT, "Map fits: the 256-curve Bruker force volume", lines)
    print(REPORT.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
