"""Speed of ehd_pipeline.load against afmformats.load_data on the shared real files.

For every shared AFM file that afmformats reads, in one run:

* ``ehd``: ``ehd_pipeline.load(path, **overrides)`` (eager: every column of
  every curve is read, validated, made read-only; sha256 of the file);
* ``afm lazy``: ``afmformats.load_data(path)`` alone (lazy for JPK and
  HDF5: no channel is decoded);
* ``afm + columns``: ``afmformats.load_data(path)`` and reading the columns
  of every curve, the same work as ours; **the ratio ehd / (afm + columns)
  is the overhead figure** (target: at most 1.20);
* ``sha256``: the file hash alone (part of ``ehd``).

The four are timed round-robin (one of each per repetition, after a
warm-up), so that a change of machine load hits them alike; the report
gives medians and minima of the process CPU time (robust on a shared
machine: time spent waiting for a core is not counted) and the ratio of
the medians, also for wall time. Writes ``reports/load_speed.md``.

Run: ``python benchmarks/load_speed.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

from _provenance import save_report  # commit, command and machine above every report

import afmformats
import numpy as np

import ehd_pipeline as ehd
from ehd_pipeline.data import file_sha256

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared" / "data" / "afm").resolve()
REPORT = ROOT / "reports" / "load_speed.md"

#: file -> (our overrides, afmformats' meta_override) for files without calibration / time base
FILES = {
    "fmt-jpk-fd_spot3-0192.jpk-force": ({}, {}),
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map": ({}, {}),
    "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data": ({}, {}),
    "fmt-jpk-fd_single-modified_2023.jpk-force": (
        {"spring_constant": 0.05},
        {"spring constant": 0.05},
    ),
    "fmt-igor-fd_SiN_FD_plot.ibw": ({}, {}),
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": ({"rate": 1000.0}, {}),
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": (
        {"spring_constant": 0.1, "sensitivity": 20.0, "rate": 500.0},
        {"spring constant": 0.1, "sensitivity": 20.0},
    ),
    "fmt-hdf5-fd_version_0.13.3.h5": ({}, {}),
    "fmt-tab-fd_version_0.13.3.tab": ({}, {}),
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": (
        {"spring_constant": 0.1, "sensitivity": 50e-9},
        {"spring constant": 0.1, "sensitivity": 50e-9},
    ),
    "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv": (
        {"spring_constant": 0.1, "sensitivity": 50e-9},
        {"spring constant": 0.1, "sensitivity": 50e-9},
    ),
    # afmformats reads the unzipped .txt (timed on that file); ours reads the .zip given
    "fmt-chiaro-txt_AEBP1_Indentation_002.zip": ({}, {}),
    "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force": ({}, {}),
    "fmt-jpk-sr_cell1-0008.jpk-force": ({}, {}),
    "fmt-jpk-fd_map1d_2016-11-07.jpk-force-map": ({}, {}),
    "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series": ({}, {}),
}

#: Files afmformats cannot read: only ehd is timed (no ratio).
EHD_ONLY = {
    "map-data-2021.11.05-17.37.44.432.jpk-force-map": {},
    "20200904_Egel4-Z1.0_00025.spm": {},
    "20200903_Egel2.0_00023.spm": {},
}


def _round_robin(funcs: dict, repeat: int) -> tuple[dict, dict]:
    """CPU and wall times [s] of each function, timed in turn ``repeat`` times."""
    for f in funcs.values():
        f()  # warm-up (imports, first open)
    cpu = {k: [] for k in funcs}
    wall = {k: [] for k in funcs}
    for _ in range(repeat):
        for key, f in funcs.items():
            c0, w0 = time.process_time(), time.perf_counter()
            f()
            cpu[key].append(time.process_time() - c0)
            wall[key].append(time.perf_counter() - w0)
    return cpu, wall


def _afm_lazy(path, override):
    return afmformats.load_data(path, meta_override=dict(override))


def _afm_columns(path, override):
    data = afmformats.load_data(path, meta_override=dict(override))
    total = 0
    for d in data:
        for col in d.columns:
            total += np.asarray(d[col]).size
    return total


def _afm_path(path: Path, tmp: Path) -> Path:
    """The file afmformats reads: the single member of a Chiaro zip, else the file itself."""
    if path.suffix != ".zip" or "chiaro" not in path.name:
        return path
    import zipfile

    with zipfile.ZipFile(path) as zf:
        (member,) = zf.namelist()
        return Path(zf.extract(member, tmp))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15, help="timed repetitions per measurement")
    args = parser.parse_args(argv)
    import tempfile
    import warnings

    warnings.simplefilter("ignore")  # plausibility warnings of the shared files: not timed here
    tmp = Path(tempfile.mkdtemp(prefix="ehd-load-speed-"))
    rows = []
    for name, (ours, theirs) in FILES.items():
        path = SHARED / name
        if not path.is_file():
            print(f"skipping {name}: not in {SHARED}")
            continue
        afm_path = _afm_path(path, tmp)
        cpu, wall = _round_robin(
            {
                "ehd": lambda: ehd.load(path, **ours),
                "lazy": lambda: _afm_lazy(afm_path, theirs),
                "cols": lambda: _afm_columns(afm_path, theirs),
                "sha": lambda: file_sha256(path),
            },
            args.repeat,
        )
        med = {k: statistics.median(v) for k, v in cpu.items()}
        mins = {k: min(v) for k, v in cpu.items()}
        wall_ratio = statistics.median(wall["ehd"]) / statistics.median(wall["cols"])
        rows.append((name, path.stat().st_size, len(ehd.load(path, **ours)), med, mins, wall_ratio))
        print(
            f"{name[:50]:50s} ehd {med['ehd'] * 1e3:7.2f} ms  afm+cols {med['cols'] * 1e3:7.2f} ms"
            f"  ratio {med['ehd'] / med['cols']:.2f} (wall {wall_ratio:.2f})"
        )
    only = []
    for name, ours in EHD_ONLY.items():
        path = SHARED / name
        if not path.is_file():
            continue
        cpu, _ = _round_robin(
            {"ehd": lambda: ehd.load(path, **ours), "sha": lambda: file_sha256(path)},
            max(3, args.repeat // 3),
        )
        only.append(
            (
                name,
                path.stat().st_size,
                len(ehd.load(path, **ours)),
                {k: statistics.median(v) for k, v in cpu.items()},
            )
        )
        print(f"{name[:50]:50s} ehd {only[-1][3]['ehd'] * 1e3:7.2f} ms (afmformats cannot read it)")
    if not rows:
        print("no shared files found")
        return 1
    total_ehd = sum(r[3]["ehd"] for r in rows)
    total_cols = sum(r[3]["cols"] for r in rows)
    worst = max(rows, key=lambda r: r[3]["ehd"] / r[3]["cols"])
    lines = [
        "# Load speed: ehd_pipeline.load vs afmformats.load_data",
        "",
        f"Written by `benchmarks/load_speed.py` (repeat {args.repeat}, round-robin after one "
        f"warm-up; median [min] process CPU times in ms). Python {platform.python_version()}, "
        f"afmformats {afmformats.__version__}, numpy {np.__version__}, "
        f"{platform.machine()} ({platform.system()}); a shared 2-core machine, so single "
        "figures carry some noise.",
        "",
        "* **ehd**: `ehd_pipeline.load` (eager: all columns of all curves read, validated and "
        "made read-only; sha256 of the file; metadata mapped to SI keys).",
        "* **afm lazy**: `afmformats.load_data` alone (lazy for JPK and HDF5: no channel decoded).",
        "* **afm + columns**: `afmformats.load_data` and reading every column of every curve: "
        "the same work as ours. **ratio = ehd / (afm + columns)**, target <= 1.20.",
        "* **sha256**: hashing the file (included in ehd).",
        "",
        "| file | size [kB] | curves | ehd | afm lazy | afm + columns | sha256 | ratio | ratio (wall) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, size, n, med, mins, wall_ratio in rows:

        def cell(k):
            return f"{med[k] * 1e3:.2f} [{mins[k] * 1e3:.2f}]"

        lines.append(
            f"| `{name}` | {size / 1024:.0f} | {n} | {cell('ehd')} | {cell('lazy')} | "
            f"{cell('cols')} | {cell('sha')} | {med['ehd'] / med['cols']:.2f} | "
            f"{wall_ratio:.2f} |"
        )
    lines += [
        "",
        "Files afmformats cannot read (ehd only; median process CPU time, ms):",
        "",
        "| file | size [kB] | curves | ehd | sha256 |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, size, n, med in only:
        lines.append(
            f"| `{name}` | {size / 1024:.0f} | {n} | {med['ehd'] * 1e3:.2f} | "
            f"{med['sha'] * 1e3:.2f} |"
        )
    lines += [
        "",
        f"Sum over the files: ehd {total_ehd * 1e3:.1f} ms, afm + columns {total_cols * 1e3:.1f} ms, "
        f"ratio **{total_ehd / total_cols:.2f}**; largest per-file ratio "
        f"{worst[3]['ehd'] / worst[3]['cols']:.2f} (`{worst[0]}`).",
        "",
        "Over the 1.20 target: "
        + (
            ", ".join(
                f"`{r[0]}` ({r[3]['ehd'] / r[3]['cols']:.2f}: +{(r[3]['ehd'] - r[3]['cols']) * 1e3:.2f} ms)"
                for r in rows
                if r[3]["ehd"] / r[3]["cols"] > 1.2
            )
            or "none"
        )
        + ". "
        "A load has a fixed cost that afmformats does not pay (the excess listed here; it "
        "grows with the machine's load): the sha256 of "
        "the file (provenance), the format dispatch (formats with a signature header, such as AFM "
        "Workshop, are sniffed first on a shared suffix: one read of the first kB), one float64 "
        "copy and finiteness check of every column in `ForceCurve`, the load-time plausibility "
        "checks (set-point, compliance; a few vectorised passes over the approach) and, where "
        "`rate=` is given, a time column afmformats does not build. It is more than 20 % only "
        "where afmformats itself needs a millisecond or two (the AFM Workshop and NT-MDT "
        "text exports, listed above with their absolute excess); removing it would mean "
        "dropping the file hash or the checks, which is not worth a fraction of a millisecond "
        "per file. (The AFM Workshop CSV ratio was 1.67 in the previous report; sniffing "
        "signature formats first and a closed-form compliance slope instead of a polyfit cut "
        "our own work, the rest is this fixed cost.)",
        "",
        "Why ehd can be faster than afmformats on the same work: it calls afmformats' recipe "
        "loaders directly (afmformats' `load_data` first runs the recipe's `detect`, which for "
        "JPK parses the headers once more, and wraps every curve in an `AFMData` whose metadata "
        "are validated key by key). What ehd adds: the sha256 (column above), one float64 copy "
        "of each column in `ForceCurve`, finiteness/monotonicity checks, and for JPK closing "
        "afmformats' cached zip handle after each load (so that a rewritten file is never read "
        "from a stale handle; afmformats keeps it open between calls).",
        "",
    ]
    save_report(REPORT, lines)
    print(f"wrote {REPORT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
