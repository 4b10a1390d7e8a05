"""Cold start of the compiled solver (numba kernels and integrator loop): first solve without
and with the on-disk cache, against the numpy code (writes reports/solver_coldstart.md).

Each variant runs as a fresh process, ``--repeat`` times round-robin: import of the solver,
then the colloid-probe approach of ``benchmarks/solver_accuracy.py`` (N = 51, rtol = 1e-2: the
0.1 % force-error point) solved three times, then twice with the error estimate; recorded are
the process CPU times (user + system, ``time.process_time``) of the import, of the first solve
(JIT compilation or cache load, numba's import, the influence matrix), of the third (steady
state) and of the two with the estimate (the first compiles or loads the replays).

- *numba, no cache*: ``NUMBA_CACHE_DIR`` set to an empty temporary folder (as the first
  solving process of a fresh clone, e.g. CI): the kernels and the compiled loop compile;
- *numba, cached*: the same folder again (every later process);
- *numba kernels, Python loop*: ``EHD_NO_COMPILED_LOOP=1``, cached;
- *numpy code*: ``EHD_NO_NUMBA=1``.

Run: ``python benchmarks/solver_coldstart.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

from _provenance import ROOT, save_report

REPORT = ROOT / "reports" / "solver_coldstart.md"

CHILD = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
t0 = time.process_time()
import solver_accuracy as sa
t_imp = time.process_time() - t0
out = {{"import": t_imp}}
for i in range(3):
    t0 = time.process_time()
    res = sa.run("colloid probe", 51, 1e-2)
    out[f"solve{{i}}"] = time.process_time() - t0
out["first"] = out["import"] + out["solve0"]
t0 = time.process_time()  # the first solve with the error estimate: its replays compile
sa.run("colloid probe", 51, 1e-2, estimate=True)
out["est0"] = time.process_time() - t0
t0 = time.process_time()
sa.run("colloid probe", 51, 1e-2, estimate=True)
out["est1"] = time.process_time() - t0
from ehd_pipeline.solver import _kernels_nb, _loop_nb, stepping
out["numba"] = _kernels_nb.available() and "numba" in sys.modules
out["loop"] = _loop_nb.available() and stepping.USE_COMPILED_LOOP
out["F"] = res.final["force"]
print(json.dumps(out))
"""


def child(env_extra):
    env = dict(os.environ)
    env.update(env_extra)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    code = CHILD.format(bench=str(ROOT / "benchmarks"))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    rows = {
        "numba, no cache": [],
        "numba, cached": [],
        "numba kernels, Python loop": [],
        "numpy code": [],
    }
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            rows["numba, no cache"].append(child({"NUMBA_CACHE_DIR": tmp}))
            rows["numba, cached"].append(child({"NUMBA_CACHE_DIR": tmp}))
            rows["numba kernels, Python loop"].append(
                child({"NUMBA_CACHE_DIR": tmp, "EHD_NO_COMPILED_LOOP": "1"})
            )
        rows["numpy code"].append(child({"EHD_NO_NUMBA": "1"}))
    load1 = os.getloadavg()
    med = statistics.median
    L = [
        "# Cold start of the compiled solver kernels",
        "",
        f"Written by `benchmarks/solver_coldstart.py` ({args.repeat} fresh processes per "
        f"variant, round-robin). Load average (1, 5, 15 min) at the start: "
        + ", ".join(f"{x:.2f}" for x in load0)
        + "; at the end: "
        + ", ".join(f"{x:.2f}" for x in load1)
        + " (2 cores shared with other work: CPU times are inflated under load).",
        "",
        "Colloid-probe approach of `benchmarks/solver_accuracy.py` at N = 51, rtol = 1e-2, "
        "solved three times per process, then twice with the error estimate. CPU seconds (user + system of the process), "
        "median (min):",
        "",
        "| variant | import of the solver | first solve | import + first solve | third solve "
        "| first solve with error estimate | second | kernels used | compiled loop used |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rs in rows.items():

        def cell(key, rs=rs):
            v = [r[key] for r in rs]
            return f"{med(v):.3f} ({min(v):.3f})"

        L.append(
            f"| {name} | {cell('import')} | {cell('solve0')} | {cell('first')} | {cell('solve2')} | "
            f"{cell('est0')} | {cell('est1')} | "
            f"{'yes' if all(r['numba'] for r in rs) else 'no'} | "
            f"{'yes' if all(r['loop'] for r in rs) else 'no'} |"
        )
    forces = {name: rs[0]["F"] for name, rs in rows.items()}
    f0 = forces["numpy code"]
    dev = max(abs(f / f0 - 1) for f in forces.values())
    nc = med([r["first"] for r in rows["numba, no cache"]])
    ca = med([r["first"] for r in rows["numba, cached"]])
    npf = med([r["first"] for r in rows["numpy code"]])
    L += [
        "",
        f"- Import + first solve of a process without the cache (it compiles the kernels "
        f"and the loop): "
        f"{nc - npf:.2f} s more than with the numpy code; with the cache (every "
        f"later process: `__pycache__` beside `ehd_pipeline/solver/_kernels_nb.py` and "
        f"`_loop_nb.py`, or "
        f"`NUMBA_CACHE_DIR`) {ca - npf:+.2f} s (numba's import and the cache load).",
        f"- The first solve with an error estimate (`solve(..., error_estimate=True)`, the "
        f"default of `numerics.error_estimate`) in a process without the cache compiles the "
        f"replays too: "
        f"{med([r['est0'] - r['est1'] for r in rows['numba, no cache']]):.2f} s more than "
        f"the second one; cached "
        f"{med([r['est0'] - r['est1'] for r in rows['numba, cached']]):+.2f} s.",
        "- `import ehd_pipeline` and `ehd --help` do not import numba (it is imported when "
        "the first solver system is built; `tests/test_cli.py` checks the CLI imports).",
        f"- Final force of the four variants: largest relative difference {dev:.1e} "
        "(the kernels reproduce the numpy code to round-off; the compiled loop is the "
        "Python loop, bit for bit: `tests/solver/test_loop_nb.py`).",
    ]
    save_report(REPORT, L)
    print("\n".join(L))


if __name__ == "__main__":
    main()
