"""CPU time of one indentation fit (ehd_pipeline.analysis.indentation.fit_indentation).

For each shared single force curve below (loaded and preprocessed once, with the default
pipeline) and each model (``hertz``, ``sneddon_sphere`` with R = 10 um, ``cone`` and
``pyramid`` with a half angle of 25 deg, nu = 0.5; the default settings otherwise: the
approach, contact fitted, effective-variance weights), the fit is repeated and the
process CPU time (``time.process_time``) per fit is reported: the median and the minimum
over ``--repeat`` blocks of ``--fits`` fits each, after one warm-up fit. The models are
timed round-robin (one block of each per repetition), so that a change of machine load
hits them alike. The table also gives what was fitted (E, the contact point, their
standard errors, the status) and the cost counters (``nfev`` of the lmfit fit,
``nfev_profile`` of the start profile), so that a speed change can be checked for
unchanged results.

Writes ``reports/indentation_speed.md``; ``--json PATH`` also writes the values and
timings (to compare two commits: ``--compare OLD.json`` adds the differences to the
report).

Run: ``python benchmarks/indentation_speed.py [--repeat N] [--fits M]``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import ehd_pipeline as ehd
from ehd_pipeline.analysis import indentation as ind
from ehd_pipeline.analysis import stages as st

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared" / "data" / "afm").resolve()
if not SHARED.exists():
    SHARED = Path("/work/shared/data/afm")
REPORT = ROOT / "reports" / "indentation_speed.md"

#: The shared single curves (file -> loader overrides); spot3 first (the reference).
FILES = {
    "fmt-jpk-fd_spot3-0192.jpk-force": {},
    "fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force": {},
    "fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force": {},
    "fmt-hdf5-fd_version_0.13.3.h5": {},
    "fmt-tab-fd_version_0.13.3.tab": {},
}

RADIUS = 10e-6
HALF_ANGLE = math.radians(25.0)
#: model -> its fixed values (SI)
MODELS = {
    "hertz": {"radius": RADIUS, "poisson_ratio": 0.5},
    "sneddon_sphere": {"radius": RADIUS, "poisson_ratio": 0.5},
    "cone": {"half_angle": HALF_ANGLE, "poisson_ratio": 0.5},
    "pyramid": {"half_angle": HALF_ANGLE, "poisson_ratio": 0.5},
}


def prepared(name: str):
    """The first curve of a shared file after the default pipeline."""
    curve = ehd.load(SHARED / name, **FILES[name])[0]
    return st.run_pipeline(curve, list(st.DEFAULT_PIPELINE))


def values_of(fit) -> dict:
    """What a fit gave (SI) and what it cost (evaluations)."""
    rep = fit.report
    return {
        "status": fit.status,
        "E": rep.value("youngs_modulus"),
        "E_stderr": rep.stderr("youngs_modulus"),
        "contact": fit.contact_position,
        "contact_stderr": fit.contact_uncertainty,
        "baseline_offset": rep.value("baseline_offset"),
        "redchi": rep.redchi,
        "nfev": rep.nfev,
        "nfev_profile": fit.nfev_profile,
    }


def time_block(prep, settings, values, fits: int) -> float:
    """CPU seconds per fit over ``fits`` fits."""
    t0 = time.process_time()
    for _ in range(fits):
        ind.fit_indentation(prep, settings, values=values)
    return (time.process_time() - t0) / fits


def measure(repeat: int, fits: int, files=None) -> list[dict]:
    rows = []
    for name in files or FILES:
        prep = prepared(name)
        cases = {m: (ind.IndentationSettings(model=m), v) for m, v in MODELS.items()}
        first = {m: ind.fit_indentation(prep, s, values=v) for m, (s, v) in cases.items()}
        times = {m: [] for m in cases}
        for _ in range(repeat):
            for m, (s, v) in cases.items():
                times[m].append(time_block(prep, s, v, fits))
        for m in cases:
            rows.append(
                {
                    "file": name,
                    "model": m,
                    "points": int(first[m].arrays["separation"][0].size),
                    "ms_median": 1e3 * statistics.median(times[m]),
                    "ms_min": 1e3 * min(times[m]),
                    **values_of(first[m]),
                }
            )
    return rows


def _fmt(v, spec):
    return "--" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def report(rows, repeat, fits, old=None) -> list[str]:
    lines = [
        "# Indentation fit speed: CPU time per fit_indentation",
        "",
        f"Written by `benchmarks/indentation_speed.py` (repeat {repeat} blocks of {fits} fits, "
        "round-robin over the models after one warm-up; median [min] process CPU time per fit "
        "in ms). Each curve is loaded and preprocessed once (default pipeline); a fit is "
        "`fit_indentation(prep, IndentationSettings(model=...), values=...)` with R = 10 um "
        "(hertz, sneddon_sphere) or a half angle of 25 deg (cone, pyramid), nu = 0.5, the "
        "approach, contact fitted, effective-variance weights. Target: <= 5 ms per fit. "
        "`nfev`: evaluations of the lmfit fit; `profile`: evaluations of the start profile "
        "(one per trial contact, a grid counts its points).",
        "",
        "| file | model | points | CPU ms / fit | E [Pa] | E stderr | contact [m] | "
        "contact stderr [nm] | status | nfev | profile |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['file']}` | {r['model']} | {r['points']} | "
            f"{r['ms_median']:.2f} [{r['ms_min']:.2f}] | {_fmt(r['E'], '.2f')} | "
            f"{_fmt(r['E_stderr'], '.2f')} | {_fmt(r['contact'], '.6e')} | "
            f"{_fmt((r['contact_stderr'] or math.nan) * 1e9, '.4f')} | {r['status']} | "
            f"{r['nfev']} | {r['nfev_profile']} |"
        )
    if old:
        prev = {(r["file"], r["model"]): r for r in old["rows"]}
        lines += [
            "",
            f"## Against `{old.get('commit', 'the previous run')}`",
            "",
            "Differences of this run's values from the compared run's (same curves and "
            "settings): speed-up = old CPU time / new (medians). Against a run before commit "
            "9314618, the effective-variance values differ where the old start profile had "
            "lost the modulus (its unscaled least squares: E ~ 0 at shallow contacts, so a "
            "spurious start, and the weights computed there); with uniform weights they agree "
            "to lmfit's convergence.",
            "",
            "| file | model | old ms | new ms | speed-up | dE [Pa] | d contact [nm] | "
            "d E stderr [%] | d contact stderr [%] | status |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for r in rows:
            o = prev.get((r["file"], r["model"]))
            if o is None:
                continue

            def rel(a, b):
                if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
                    return math.nan
                return 100 * (a / b - 1)

            def diff(a, b, scale=1.0):
                if a is None or b is None:
                    return math.nan
                return (a - b) * scale

            same = "same" if r["status"] == o["status"] else f"{o['status']} -> {r['status']}"
            lines.append(
                f"| `{r['file']}` | {r['model']} | {o['ms_median']:.2f} | {r['ms_median']:.2f} | "
                f"{o['ms_median'] / r['ms_median']:.1f} | {_fmt(diff(r['E'], o['E']), '.3g')} | "
                f"{_fmt(diff(r['contact'], o['contact'], 1e9), '.3g')} | "
                f"{_fmt(rel(r['E_stderr'], o['E_stderr']), '.2g')} | "
                f"{_fmt(rel(r['contact_stderr'], o['contact_stderr']), '.2g')} | {same} |"
            )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="blocks per model (median, min)")
    ap.add_argument("--fits", type=int, default=10, help="fits per block")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON here")
    ap.add_argument("--compare", type=Path, help="a --json file of an earlier run")
    ap.add_argument("--report", type=Path, default=REPORT)
    ap.add_argument(
        "--file", action="append", choices=sorted(FILES), help="only this file (repeatable)"
    )
    args = ap.parse_args(argv)
    rows = measure(args.repeat, args.fits, args.file)
    old = json.loads(args.compare.read_text()) if args.compare else None
    save_report(args.report, report(rows, args.repeat, args.fits, old))
    if args.json:
        from _provenance import commit

        args.json.write_text(json.dumps({"commit": commit(), "rows": rows}, indent=1))
    for r in rows:
        print(
            f"{r['file'][:40]:40s} {r['model']:15s} {r['ms_median']:8.2f} "
            f"[{r['ms_min']:.2f}] ms  E={r['E']:.3f} nfev={r['nfev']} profile={r['nfev_profile']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
