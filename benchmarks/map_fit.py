"""Map fits: the 256-curve Bruker force volume and a synthetic 128 x 128 QI map (writes
reports/map_fit.md).

Part 1, ``../shared/data/afm/20200903_Egel2.0_00023.spm`` (16 x 16 grid, a hydrogel
indented by a colloid probe), read as a stream (:func:`ehd_pipeline.io.iter_curves`):

* reading the file;
* preprocessing and the contact point of every curve (one process, the default
  contact method);
* the map run (preprocessing, contact, the screen and the drainage+drag+dlvo fit of
  each curve, map defaults: 300 evaluations and 30 s per curve at most) in
  ``--processes`` worker processes, for the default analysis and for the approach
  only (``segment: approach``, the pre-contact part a rigid-wall model could describe
  on a gel), with the status counts; CPU time of the parent and its workers, wall time.

Part 2, a synthetic 128 x 128 JPK QI map (:mod:`_synthetic_qi`: the real QI file's
layout and headers, 16 384 pixels, hard-wall contact curves of 600 points with white
noise and no surface force) written to a temporary folder and run as a map straight
from the file (stream, ``--processes`` workers, contact method constant_compliance);
the peak resident memory of the parent plus its workers is sampled every 0.2 s
(psutil): the sum of their RSS (pages shared after the fork counted once per process,
an upper bound) and of their PSS (shared pages split between the processes).

Also (``reports/map_fit_gel.md``, alone with ``--gel-only``): what a rigid-wall fit of the
force volume's curves would fit, from the data (contact slope, the compliance contact's
distance inside the onset, indentation, the retract's adhesion, the Reynolds force beyond
the contact's uncertainty against the noise).

Targets (issue): contact points and fits of the 256 curves in <= 30 s on 2 cores; the
128 x 128 QI map in <= 2 GB resident. The machine is shared: the load average is
recorded before and after each part. Run: ``python benchmarks/map_fit.py
[--processes 2] [--qi 128]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _provenance import ROOT, write_report

REPORT = ROOT / "reports" / "map_fit.md"
GEL_REPORT = ROOT / "reports" / "map_fit_gel.md"
FV = ROOT.parent / "shared" / "data" / "afm" / "20200903_Egel2.0_00023.spm"


def _cpu():
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class _Memory:
    """Peak of sum(RSS) and sum(PSS) of this process and its children, sampled."""

    def __init__(self, every=0.2):
        import psutil

        self.me = psutil.Process()
        self.every = every
        self.rss = self.pss = 0.0
        self.workers = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self):
        procs = [self.me] + self.me.children(recursive=True)
        rss = pss = 0.0
        for p in procs:
            try:
                info = p.memory_full_info()
            except Exception:  # noqa: BLE001 - a worker that just ended
                continue
            rss += info.rss
            pss += getattr(info, "pss", info.rss)
        self.rss, self.pss = max(self.rss, rss), max(self.pss, pss)
        self.workers = max(self.workers, len(procs) - 1)

    def _run(self):
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.every)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self._sample()


def _experiment(folder: Path, data: Path, analysis: dict):
    import yaml

    from ehd_pipeline.workflow import load_experiment

    folder.mkdir(parents=True, exist_ok=True)
    link = folder / data.name
    if not link.exists():
        link.symlink_to(data)
    doc = {
        "instrument": "afm",
        "probe": {"radius": 5e-6},
        "fluid": {"viscosity": 8.9e-4, "temperature": 298.15},
        "wall": {"model": "rigid"},
        "analysis": analysis,
        "runs": {"map": {"files": [data.name]}},
    }
    (folder / "experiment.yaml").write_text(yaml.safe_dump(doc))
    exp = load_experiment(folder)
    return exp, exp.run("map")


def _counts(rec):
    from ehd_pipeline.workflow._map import STATUS_CODES

    return ", ".join(
        f"{c} {int(rec.statistics[f'count_{c}'])}"
        for c in STATUS_CODES
        if f"count_{c}" in rec.statistics
    )


def _map(exp, run, source, n):
    from ehd_pipeline.workflow import _afm
    from ehd_pipeline.workflow._map import analyse_map

    t0, c0 = time.perf_counter(), _cpu()
    (rec,) = analyse_map(
        exp, run, source, _afm.models_of(run.analysis), lambda line: None, n_curves=n
    )
    return rec, time.perf_counter() - t0, _cpu() - c0


class _Record:
    """The map record's statistics, settings and arrays, read from the results file
    without its raw curves (read_results would load all of them)."""

    def __init__(self, h5, name):
        import numpy as np

        g = h5["analysis"][name]
        self.statistics = json.loads(g.attrs["statistics"])
        self.settings = json.loads(g.attrs["settings"])
        self.arrays = {
            k: type("A", (), {"values": np.asarray(v)})() for k, v in g["arrays"].items()
        }


def _workflow_map(exp, path, out):
    """The map run as a user runs it (``ehd run``/``ehd fit --map``): run_analysis streams
    the file twice (fits; raw curves into the results file)."""
    import h5py

    from ehd_pipeline.workflow import run_analysis

    t0, c0 = time.perf_counter(), _cpu()
    run_analysis(exp, "map", out, overwrite=True)
    t, c = time.perf_counter() - t0, _cpu() - c0
    with h5py.File(out, "r") as h5:
        (name,) = [k for k in h5["analysis"] if k.startswith("map-")]
        rec = _Record(h5, name)
    return rec, t, c


def force_volume(processes: int, d: Path) -> list[str]:
    import numpy as np

    from ehd_pipeline.io import iter_curves
    from ehd_pipeline.workflow import _afm

    lines = [f"## 1. The 256-curve Bruker force volume `{FV.name}`", ""]
    load0 = _load()
    t0, c0 = time.perf_counter(), _cpu()
    curves = list(iter_curves(FV))
    t_load, c_load = time.perf_counter() - t0, _cpu() - c0
    exp, run = _experiment(d / "fv", FV, {"map_processes": processes})
    t0, c0 = time.perf_counter(), _cpu()
    records, prepared = _afm._preprocess(exp, run, curves, lambda line: None)
    t_pre, c_pre = time.perf_counter() - t0, _cpu() - c0
    ok_pre = sum(r.status == "success" for r in records)
    method = records[0].settings.get("contact_method_used")
    chosen = {p.contact.details.get("chosen", p.contact.method) for p in prepared if p is not None}
    del curves, records, prepared
    rows = [
        "| step | wall [s] | CPU [s] (parent + workers) |",
        "|---|---|---|",
        f"| read (iter_curves, 256 curves) | {t_load:.2f} | {c_load:.2f} |",
        f"| preprocessing + contact ({method}: {', '.join(sorted(chosen))}), 1 process, "
        f"{ok_pre} of 256 curves | {t_pre:.2f} | {c_pre:.2f} |",
    ]
    runs = {}
    for label, analysis in (
        ("default analysis (both segments)", {}),
        ("approach only (segment: approach)", {"segment": "approach"}),
    ):
        exp, run = _experiment(d / "fv", FV, {"map_processes": processes, **analysis})
        rec, t, c = _map(exp, run, iter_curves(FV), 256)
        runs[label] = (rec, t)
        rows.append(
            f"| map run, {label}: preprocessing, contact, screen, fit drainage+drag+dlvo; "
            f"{processes} processes | {t:.2f} | {c:.2f} |"
        )
    lines += [f"Load average before: {load0}; after: {_load()}.", ""] + rows + [""]
    for label, (rec, t) in runs.items():
        lines.append(f"- Statuses, {label}: {_counts(rec)}.")
        fitted = rec.arrays["status"].values == 0
        notes = []
        for p in ("zero_offset", "slip_length", "drag_coefficient"):
            if p in rec.arrays and fitted.any():
                v = rec.arrays[p].values[fitted]
                notes.append(f"{p} median {np.median(v):.3g} {rec.arrays[p].unit}")
        if notes:
            lines.append(f"  Fitted curves: {'; '.join(notes)}.")
        lines.append(f"  Message: {rec.message[:900]}")
    t_default = runs["default analysis (both segments)"][1]
    met = "met" if t_default <= 30 else "not met"
    lines += [
        "",
        f"Target (contact points and fits of the 256 curves in <= 30 s on 2 cores), default "
        f"analysis: {met} ({t_default:.1f} s wall for the whole map run; the contact points "
        f"alone {t_pre:.1f} s in one process).",
        "",
    ]
    return lines


def gel_diagnostics(d: Path) -> list[str]:
    """What a rigid-wall force fit of the force volume's curves would fit (medians over the
    256 curves, from the data): the contact definitions, the retract's adhesion and the
    Reynolds drainage force the ramp speed gives beyond the contact's uncertainty."""
    import numpy as np

    from ehd_pipeline.analysis import contact as ct
    from ehd_pipeline.analysis import stages as st
    from ehd_pipeline.io import iter_curves
    from ehd_pipeline.workflow import _afm

    exp, run = _experiment(d / "fv", FV, {})
    mu, radius = exp.config["fluid"]["viscosity"], exp.config["probe"]["radius"]
    rows = {k: [] for k in ("ratio", "cc_inside", "u", "adhesion", "indent", "reynolds", "speed")}
    for curve in iter_curves(FV):
        _, (p,) = _afm._preprocess(exp, run, [curve], lambda line: None)
        if p is None:
            continue
        cc = ct.find_contact(st.contact_input(p, "approach"), "constant_compliance")
        rows["ratio"].append(cc.details["compliance_ratio"])
        rows["cc_inside"].append(p.contact.position - cc.position)
        rows["u"].append(p.contact.uncertainty)
        beyond = p.retract & (p.separation > 0)
        rows["adhesion"].append(-np.min(p.force[beyond]) if beyond.any() else np.nan)
        rows["indent"].append(-np.min(p.separation[p.approach]))
        m = p.approach & (p.separation > 3 * p.contact.uncertainty)
        f = 6 * np.pi * mu * radius**2 * np.abs(p.velocity[m]) / p.separation[m]
        rows["reynolds"].append(np.max(f) / p.baseline.scatter("approach") if m.any() else 0)
        rows["speed"].append(np.median(np.abs(p.piezo_velocity[p.approach])))
    med = {k: float(np.nanmedian(v)) for k, v in rows.items()}
    q = {k: np.nanpercentile(v, [10, 90]) for k, v in rows.items()}
    n = len(rows["ratio"])
    return [
        f"## What a rigid-wall fit of `{FV.name}` would fit ({n} curves; median, 10-90 %)",
        "",
        f"- Constant-compliance contact slope {med['ratio']:.3g} x k "
        f"({q['ratio'][0]:.3g}-{q['ratio'][1]:.3g}; a hard wall gives ~1): a compliant "
        f"sample. Its contact lies {med['cc_inside'] * 1e9:.0f} nm "
        f"({q['cc_inside'][0] * 1e9:.0f}-{q['cc_inside'][1] * 1e9:.0f} nm) inside the onset "
        "of the force (the default consensus contact): with it, the points at positive "
        "separation next to the contact are indentation of the gel.",
        f"- The approach goes {med['indent'] * 1e9:.0f} nm past the onset (indentation); on "
        f"the retract the gel pulls on the probe with up to {med['adhesion'] * 1e9:.2f} nN "
        f"({q['adhesion'][0] * 1e9:.2f}-{q['adhesion'][1] * 1e9:.2f} nN) at positive "
        "separation (the force's most negative value beyond the onset): the gel follows "
        "the adhering probe, so retract points at positive separation are not out of "
        "contact. The map screen names both cases 'compliant_sample'.",
        f"- Ramp speed {med['speed'] * 1e6:.2f} um/s, probe radius {radius * 1e6:g} um: the "
        "largest rigid-wall, no-slip Reynolds force 6 pi mu R^2 v / D on the approach points "
        "farther than 3 contact uncertainties (3 x "
        f"{med['u'] * 1e9:.0f} nm) from the onset is {med['reynolds']:.2g} x the noise per "
        f"point ({q['reynolds'][0]:.2g}-{q['reynolds'][1]:.2g}): the drainage term is at "
        "the noise level there; a fit of the approach alone either detects no force "
        "('no_signal'), detects one of the wrong sign for drainage ('drainage_mismatch'), or "
        "fits a baseline curvature with a drainage term whose zero offset and slip length "
        "wander (part 1: 'stopped_at_cap').",
    ]


def qi_map(processes: int, n: int, d: Path) -> list[str]:
    from _synthetic_qi import write_synthetic_qi

    path = d / f"synthetic_{n}x{n}.jpk-qi-data"
    t0 = time.perf_counter()
    write_synthetic_qi(path, n, n)
    t_gen = time.perf_counter() - t0
    exp, run = _experiment(
        d / "qi",
        path,
        {"map_processes": processes, "contact_methods": ["constant_compliance"]},
    )
    load0 = _load()
    with _Memory() as mem:
        rec, t, c = _workflow_map(exp, path, d / "qi.h5")
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rss_child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    gb = 1024**3
    met = "met" if mem.rss <= 2 * gb else "not met"
    contact = rec.arrays["contact"].values
    return [
        f"## 2. A synthetic {n} x {n} JPK QI map ({n * n} curves)",
        "",
        f"Written in {t_gen:.0f} s ({path.stat().st_size / 1e6:.0f} MB, the real QI file's "
        "layout; benchmarks/_synthetic_qi.py). Run as a user runs it (`run_analysis`, what "
        "`ehd run` and `ehd fit --map` call): the file streamed twice, once for the fits "
        "and once while its raw curves are written into the HDF5 results, "
        f"{processes} worker processes, chunks of {int(rec.settings['chunk'])} curves. Load "
        f"average before: {load0}; after: {_load()}.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| wall time of the map run, results file included | {t:.0f} s "
        f"({t / (n * n) * 1e3:.1f} ms per curve) |",
        f"| CPU time, parent + workers | {c:.0f} s |",
        f"| peak sum of RSS, parent + {mem.workers} workers (sampled every 0.2 s) | "
        f"{mem.rss / gb:.3f} GB |",
        f"| peak sum of PSS, parent + workers | {mem.pss / gb:.3f} GB |",
        f"| peak RSS of the parent / of the largest worker (ru_maxrss) | {rss_self:.0f} MB / "
        f"{rss_child:.0f} MB |",
        f"| most curves the parent held at once | {int(rec.statistics['max_curves_held'])} |",
        f"| contact points found | {int((contact == contact).sum())} of {n * n} |",
        "",
        f"Statuses: {_counts(rec)}. What is run per curve: reading, the preprocessing "
        "stages, the constant-compliance contact and the fit's screen; these curves hold "
        "no force out of contact (white noise only), so the screen ends each before a fit "
        "('no_signal'; a 3-sigma detection by chance is 'drainage_mismatch' or a fit). A "
        "fit, when it runs, costs 0.3-1.5 s per curve (part 1): fitting all 16 384 would "
        "take 1.5-7 h on 2 cores, not run here; the memory a fit adds is its worker's.",
        "",
        f"Target (<= 2 GB resident for the 128 x 128 QI map): {met} "
        f"({mem.rss / gb:.2f} GB, sum of RSS).",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--qi", type=int, default=128, help="grid size of the synthetic QI map")
    ap.add_argument("--qi-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--gel-only", action="store_true", help=f"write only {GEL_REPORT.relative_to(ROOT)}"
    )
    args = ap.parse_args(argv)
    import warnings

    warnings.simplefilter("ignore")
    if args.qi_only:  # part 2 in a fresh interpreter: its memory is the QI map run's alone
        with tempfile.TemporaryDirectory() as d:
            print(json.dumps(qi_map(args.processes, args.qi, Path(d))))
        return 0
    with tempfile.TemporaryDirectory() as d:
        gel = gel_diagnostics(Path(d))
    write_report(GEL_REPORT, "Map fits: what the force volume's curves hold", gel)
    print(GEL_REPORT.read_text())
    if args.gel_only:
        return 0
    with tempfile.TemporaryDirectory() as d:
        lines = force_volume(args.processes, Path(d))
    out = subprocess.run(
        [sys.executable, __file__, "--qi-only", "--processes", str(args.processes)]
        + ["--qi", str(args.qi)],
        capture_output=True,
        text=True,
        check=True,
    )
    lines += json.loads(out.stdout.strip().splitlines()[-1])
    lines += [
        "",
        "Part 2 runs in a fresh interpreter (started by this script), so that the memory "
        "measured is that of the QI map run, not part 1's.",
    ]
    write_report(REPORT, "Map fits: a force volume and a synthetic QI map", lines)
    print(REPORT.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
