"""Mutation fuzzing of every shared instrument file and every example: reports/robustness.md.

Each case is a mutated copy of one source file, written to a fresh folder
(with the files read together with it: a FECO stack's sidecar and mercury
exposure, an SFA file's series, an experiment's data files), then read the
way the package reads it (:func:`ehd_pipeline.load`, ``load_experiment``,
``read_sidecar``). Mutations (deterministic for a seed):

* ``truncate`` -- cut at a random offset (half of them in the first 4 kB);
* ``flip`` -- 1 to 8 random bytes replaced (half of them in the header);
* ``header`` -- a number in the first 8 kB (or, in a zip, in a random
  property/text member) replaced by 0, -1, 1e300, 1e-300, nan, -0.5 or
  99999999999;
* ``zip`` -- (zip archives) a member dropped, cut short, or replaced by
  64 MiB of zeros (a zip bomb of a few kB).

Each outcome is one of

* ``clean error`` -- an :class:`~ehd_pipeline.errors.EhdError`;
* ``loaded`` -- a result that passes the checks below;
* ``silent-wrong`` -- loaded, but impossible by the file's own header: a
  curve whose number of points differs from what the header declares
  (afmformats' ``point count``, JPK's ``force-segment-header.num-points``
  of every segment, read here independently of the loaders), or a
  calibration outside :data:`ehd_pipeline._calibration.BOUNDS`;
* ``foreign`` -- any other exception (a bug);
* ``hang`` -- more than :data:`HANG_S` of CPU time (a SIGPROF timer
  interrupts it; CPU time, so that a busy shared machine is not a hang), or,
  inside C code, killed by the CPU limit of its forked child or after
  :data:`WALL_S` of wall time (every case runs in a child process).

Run (niced, a few minutes on 2 cores)::

    nice -n 10 python benchmarks/robustness.py [--cases 10000] [--seed 0]

``tests/test_robustness.py`` runs a small, fixed subset of the same cases.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import random
import re
import shutil
import signal
import sys
import tempfile
import time
import warnings
import zipfile
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_AFM = (ROOT / ".." / "shared" / "data" / "afm").resolve()
EXAMPLES = ROOT / "raw_examples"
#: A case using more CPU time than this is a hang [s] (CPU, not wall: the machine is shared).
HANG_S = 20.0
#: The replacement numbers of a header edit.
EXTREMES = (b"0", b"-1", b"1e300", b"1e-300", b"nan", b"-0.5", b"99999999999")
KINDS = ("truncate", "flip", "header", "zip")
OUTCOMES = ("loaded", "clean error", "silent-wrong", "foreign", "hang")

#: Metadata the formats without calibration need, so that their parsers are exercised.
OVERRIDES = {
    "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt": {
        "spring_constant": 0.1,
        "sensitivity": 20.0,
        "rate": 500.0,
    },
    "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": {"rate": 1000.0},
    "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv": {"rate": 1000.0},
    "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": {
        "spring_constant": 0.1,
        "sensitivity": 50e-9,
        "rate": 1000.0,
    },
    "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": {
        "spring_constant": 0.05,
        "sensitivity": 50e-9,
    },
    "fmt-jpk-fd_single-modified_2023.jpk-force": {"spring_constant": 0.05},
}


@dataclass(frozen=True)
class Source:
    """One file to mutate: how it is read and which files go with it."""

    path: Path
    read: str  # "load", "experiment" or "sidecar"
    overrides: dict = field(default_factory=dict)
    companions: tuple = ()  # copied unchanged beside the mutated file


def sources() -> list[Source]:
    """Every shared AFM file and every example file, with how to read it."""
    out = []
    if SHARED_AFM.is_dir():
        for p in sorted(SHARED_AFM.iterdir()):
            if p.is_file() and p.suffix != ".md":
                out.append(Source(p, "load", OVERRIDES.get(p.name, {})))
    for folder in sorted(q for q in EXAMPLES.iterdir() if q.is_dir()):
        files = sorted(q for q in folder.iterdir() if q.is_file() and q.name != "truth.json")
        for p in files:
            others = tuple(q for q in files if q != p)
            if p.name == "experiment.yaml":
                out.append(Source(p, "experiment", companions=others))
            elif p.name.endswith(".feco.yaml"):
                out.append(Source(p, "sidecar", companions=others))
            elif p.name.endswith(".series.csv") or p.name.startswith("hg_"):
                continue  # read with their main file (mutated through it below)
            else:
                md = {}
                if folder.name.startswith("afm"):
                    doc = (folder / "experiment.yaml").read_text()
                    m = re.search(r"spring_constant:\s*([0-9.eE+-]+)", doc)
                    md = {"spring_constant": float(m.group(1))} if m else {}
                out.append(Source(p, "load", md, companions=others))
    return out


# -- mutations ---------------------------------------------------------------
_NUMBER = re.compile(rb"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def _edit_number(data: bytes, rng: random.Random, limit: int = 8192) -> tuple[bytes, str]:
    hits = list(_NUMBER.finditer(data[:limit]))
    if not hits:
        return _flip(data, rng)
    m = rng.choice(hits)
    new = rng.choice(EXTREMES)
    return data[: m.start()] + new + data[
        m.end() :
    ], f"number {m.group().decode()!r} -> {new.decode()}"


def _flip(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    buf = bytearray(data)
    n = rng.randint(1, 8)
    span = min(len(buf), 4096) if rng.random() < 0.5 else len(buf)
    for _ in range(n):
        buf[rng.randrange(span)] = rng.randrange(256)
    return bytes(buf), f"{n} byte(s) replaced in the first {span} bytes"


def _truncate(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    span = min(len(data), 4096) if rng.random() < 0.5 else len(data)
    cut = rng.randrange(max(span, 1))
    return data[:cut], f"cut at byte {cut} of {len(data)}"


def _is_zip(data: bytes) -> bool:
    return data[:4] == b"PK\x03\x04"


def _rezip(data: bytes, edit) -> bytes:
    out = io.BytesIO()
    with (
        zipfile.ZipFile(io.BytesIO(data)) as zin,
        zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout,
    ):
        for info in zin.infolist():
            member = edit(info.filename, zin.read(info))
            if member is not None:
                zout.writestr(info.filename, member)
    return out.getvalue()


def _zip_member(data: bytes, rng: random.Random, kind: str) -> tuple[bytes, str]:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = [i.filename for i in z.infolist() if not i.filename.endswith("/")]
    except (zipfile.BadZipFile, ValueError):
        return _flip(data, rng)
    if not names:
        return _flip(data, rng)
    if kind == "header":
        texty = [n for n in names if n.endswith((".properties", ".csv", ".txt"))] or names
        target = rng.choice(texty)
        note = []

        def edit(name, member):
            if name == target:
                member, what = _edit_number(member, rng, limit=len(member))
                note.append(what)
            return member

        return _rezip(data, edit), f"member {target}: {note[0] if note else 'unchanged'}"
    target = rng.choice(names)
    action = rng.choice(("drop", "cut", "bomb") if rng.random() < 0.2 else ("drop", "cut"))

    def edit(name, member):
        if name != target:
            return member
        if action == "drop":
            return None
        if action == "cut":
            return member[: rng.randrange(max(len(member), 1))]
        return bytes(64 * 2**20)

    return _rezip(data, edit), f"member {target}: {action}"


def _h5_attribute(path: Path, rng: random.Random) -> str:
    import h5py
    import numpy as np

    with h5py.File(path, "r+") as h5:
        found = []
        h5.visititems(lambda name, obj: found.extend((obj, k) for k in obj.attrs))
        found.extend((h5, k) for k in h5.attrs)
        numeric = [
            (o, k)
            for o, k in found
            if np.ndim(o.attrs[k]) == 0
            and isinstance(o.attrs[k], (int, float, np.number))
            and not isinstance(o.attrs[k], (bool, np.bool_))
        ]
        if not numeric:
            return "no numeric attribute"
        obj, key = rng.choice(numeric)
        new = float(rng.choice(EXTREMES))
        obj.attrs[key] = new
        return f"attribute {obj.name}:{key} -> {new:g}"


def mutate(src: Source, kind: str, rng: random.Random, target: Path) -> str:
    """Write a mutated copy of ``src`` to ``target``; return what was done."""
    data = src.path.read_bytes()
    if kind == "truncate":
        new, note = _truncate(data, rng)
    elif kind == "flip":
        new, note = _flip(data, rng)
    elif kind == "header" and src.path.suffix in (".h5", ".hdf5"):
        target.write_bytes(data)
        try:
            return _h5_attribute(target, rng)
        except Exception as exc:  # noqa: BLE001 - a mutation that cannot be made is a flip
            new, note = _flip(data, rng)
            note += f" (h5 edit failed: {type(exc).__name__})"
    elif kind in ("header", "zip") and _is_zip(data):
        new, note = _zip_member(data, rng, kind)
    elif kind == "header":
        new, note = _edit_number(data, rng)
    else:
        new, note = _flip(data, rng)
        note = "zip -> " + note
    target.write_bytes(new)
    return note


# -- what the file itself declares ------------------------------------------
def _declared_points(path: Path) -> list[int] | None:
    """Points per curve as the mutated file's own header declares them, or None."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    if path.suffix == ".tab":
        m = re.search(rb'"point count":\s*(\d+)', data[:20000])
        return [int(m.group(1))] if m else None
    if _is_zip(data) and ".jpk" in path.name:
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                counts: dict[int, int] = {}
                for info in z.infolist():
                    m = re.match(
                        r"^(?:index/(\d+)/)?segments/\d+/segment-header\.properties$", info.filename
                    )
                    if not m:
                        continue
                    text = z.read(info).decode("latin-1")
                    n = re.search(r"^force-segment-header\.num-points=(\d+)", text, re.M)
                    if n is None:
                        return None
                    curve = int(m.group(1) or 0)
                    counts[curve] = counts.get(curve, 0) + int(n.group(1))
                return [counts[k] for k in sorted(counts)] or None
        except (zipfile.BadZipFile, ValueError, OSError, KeyError):
            return None
    return None


def check_loaded(path: Path, items) -> str | None:
    """Why a loaded result is impossible by the file's own header (None: it is possible)."""
    from ehd_pipeline import _calibration
    from ehd_pipeline.data import ForceCurve

    curves = [c for c in items if isinstance(c, ForceCurve)]
    for c in curves:
        for key in _calibration.KEYS:
            if key in c.metadata:
                unit = (
                    "m/A"
                    if key == "sensitivity"
                    and "m/A" in str(c.metadata["extra"].get("sensitivity_unit", ""))
                    else None
                )
                why = _calibration.calibration_problem(key, c.metadata[key], unit)
                if why:
                    return f"{key}: {why}"
    declared = _declared_points(path)
    if declared is not None and curves:
        got = [len(c) for c in curves]
        if len(declared) == len(got) and declared != got:
            return f"header declares {declared} points per curve, loaded {got}"
        if len(declared) == 1 and len(got) == 1 and declared != got:
            return f"header declares {declared[0]} points, loaded {got[0]}"
    return None


# -- running -----------------------------------------------------------------
class Hang(KeyboardInterrupt):
    """Raised by the alarm."""


@contextmanager
def _alarm(seconds: float):
    """Interrupt after ``seconds`` of CPU time (SIGPROF: a busy shared machine is no hang)."""

    def on_alarm(signum, frame):
        raise Hang(f"longer than {seconds} s of CPU")

    old = signal.signal(signal.SIGPROF, on_alarm)
    signal.setitimer(signal.ITIMER_PROF, seconds, 1.0)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


@dataclass
class Outcome:
    source: str
    kind: str
    note: str
    outcome: str
    detail: str = ""
    seconds: float = 0.0


def run_case(src: Source, kind: str, rng: random.Random, workdir: Path) -> Outcome:
    """Mutate ``src`` once and read it; classify the outcome."""
    import ehd_pipeline as ehd
    from ehd_pipeline.errors import EhdError

    case = Path(tempfile.mkdtemp(dir=workdir))
    try:
        for c in src.companions:
            shutil.copy(c, case / c.name)
        target = case / src.path.name
        note = mutate(src, kind, rng, target)
        t0 = time.process_time()
        try:
            with warnings.catch_warnings(), _alarm(HANG_S):
                warnings.simplefilter("ignore")
                if src.read == "load":
                    items = ehd.load(target, **src.overrides)
                    for c in items:  # derived columns raise only our errors
                        if hasattr(c, "tip_position"):
                            try:
                                c.force, c.tip_position()
                            except EhdError:
                                pass
                    why = check_loaded(target, items)
                elif src.read == "experiment":
                    from ehd_pipeline.workflow.experiment import load_experiment

                    load_experiment(case)
                    why = None
                else:
                    from ehd_pipeline.feco.images import read_sidecar

                    read_sidecar(target)
                    why = None
            out = ("silent-wrong", why) if why else ("loaded", "")
        except EhdError as exc:
            out = ("clean error", str(exc)[:200])
        except Hang:
            out = ("hang", f"> {HANG_S} s")
        except Exception as exc:  # noqa: BLE001 - a foreign exception is what we count
            out = ("foreign", f"{type(exc).__name__}: {str(exc)[:200]}")
        label = (
            src.path.name
            if src.path.parent == SHARED_AFM
            else f"{src.path.parent.name}/{src.path.name}"
        )
        return Outcome(label, kind, note, out[0], out[1], time.process_time() - t0)
    finally:
        shutil.rmtree(case, ignore_errors=True)


def plan(n_cases: int, srcs: list[Source], weights: list[float] | None = None) -> list[tuple]:
    """``(source, kind)`` of each case: spread over the sources (by ``weights``, at least
    :data:`MIN_PER_SOURCE` each) and, within a source, cycling through the mutation kinds."""
    weights = [1.0] * len(srcs) if weights is None else weights
    floor = min(MIN_PER_SOURCE, n_cases // max(len(srcs), 1))
    rest = n_cases - floor * len(srcs)
    total = sum(weights)
    counts = [floor + int(rest * w / total) for w in weights]
    counts[0] += n_cases - sum(counts)
    cases = []
    for src, n in zip(srcs, counts):
        kinds = [k for k in KINDS if k != "zip" or _is_zip(src.path.read_bytes()[:4])]
        cases.extend((src, kinds[j % len(kinds)]) for j in range(n))
    return cases


#: Fewest cases of any source file.
MIN_PER_SOURCE = 40


def load_costs(srcs: list[Source]) -> list[float]:
    """CPU seconds of reading each unmutated source once (weights ~ 1 / cost)."""
    out = []
    _warm_up()
    with tempfile.TemporaryDirectory(prefix="ehd-robustness-") as tmp:
        for src in srcs:
            out.append(max(run_case_isolated(src, "flip", 0.0, Path(tmp)).seconds, 1e-3))
    return out


def _warm_up() -> None:
    """Import what the readers import, once, before the children are forked."""
    import importlib

    from ehd_pipeline.io.registry import formats

    formats()
    for name in (
        "afmformats",
        "afmformats.formats",
        "h5py",
        "tifffile",
        "jsonschema",
        "yaml",
        "scipy.interpolate",
        "scipy.optimize",
        "ehd_pipeline.workflow.experiment",
        "ehd_pipeline.feco.images",
        "ehd_pipeline.feco.profiles",
    ):
        try:
            importlib.import_module(name)
        except ImportError:
            pass


#: A case still running after this wall time [s] is killed and counted as a hang.
WALL_S = 600.0


def run_case_isolated(src: Source, kind: str, seed: float, workdir: Path) -> Outcome:
    """:func:`run_case` in a forked child, so that a hang inside C code (which no Python
    signal handler interrupts) is caught too: the child's CPU time is limited
    (RLIMIT_CPU, just above :data:`HANG_S`) and it is killed after :data:`WALL_S`."""
    import os
    import resource
    import select

    label = (
        src.path.name
        if src.path.parent == SHARED_AFM
        else f"{src.path.parent.name}/{src.path.name}"
    )
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(rfd)
        code = 0
        try:
            limit = int(HANG_S) + 2
            resource.setrlimit(resource.RLIMIT_CPU, (limit, limit + 1))
            out = run_case(src, kind, random.Random(seed), workdir)
            data = json.dumps(out.__dict__).encode()
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            data = json.dumps(
                Outcome(label, kind, "", "foreign", f"{type(exc).__name__}: {exc}"[:200]).__dict__
            ).encode()
            code = 1
        os.write(wfd, data[:60000])
        os._exit(code)
    os.close(wfd)
    chunks = []
    deadline = time.monotonic() + WALL_S
    try:
        while True:
            ready, _, _ = select.select([rfd], [], [], max(deadline - time.monotonic(), 0))
            if not ready:
                os.kill(pid, signal.SIGKILL)
                break
            chunk = os.read(rfd, 65536)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(rfd)
        _, status = os.waitpid(pid, 0)
    if chunks:
        return Outcome(**json.loads(b"".join(chunks)))
    why = (
        f"killed by signal {os.WTERMSIG(status)} (CPU limit {int(HANG_S) + 2} s or wall "
        f"{WALL_S:g} s)"
        if os.WIFSIGNALED(status)
        else f"exit status {status}"
    )
    return Outcome(label, kind, "", "hang", why, 0.0)


def run_cases(
    n_cases: int, seed: int = 0, srcs: list[Source] | None = None, progress=None, weights=None
) -> list[Outcome]:
    """``n_cases`` cases over the sources and the mutation kinds (see :func:`plan`)."""
    srcs = sources() if srcs is None else srcs
    _warm_up()
    rng = random.Random(seed)
    out = []
    cases = plan(n_cases, srcs, weights)
    order = list(range(len(cases)))
    rng.shuffle(order)
    with tempfile.TemporaryDirectory(prefix="ehd-robustness-") as tmp:
        for i, k in enumerate(order):
            src, kind = cases[k]
            out.append(run_case_isolated(src, kind, rng.random(), Path(tmp)))
            if progress and (i + 1) % 500 == 0:
                progress(i + 1, out)
    return out


def tally(outcomes: list[Outcome]) -> dict:
    total = Counter(o.outcome for o in outcomes)
    return {k: total.get(k, 0) for k in OUTCOMES}


def report(outcomes: list[Outcome], seconds: float, seed: int) -> list[str]:
    t = tally(outcomes)
    cpu = sum(o.seconds for o in outcomes)
    lines = [
        f"{len(outcomes)} cases (seed {seed}) over {len({o.source for o in outcomes})} "
        f"source files, {seconds:.0f} s wall, {cpu:.0f} s CPU in the cases (a case using "
        f"more than {HANG_S:g} s of CPU is a hang). Cases per file ~ 1 / its load cost, at "
        f"least {MIN_PER_SOURCE}.",
        "",
        "| outcome | cases |",
        "|---|---|",
    ]
    lines += [f"| {k} | {t[k]} |" for k in OUTCOMES]
    lines += [
        "",
        "By mutation:",
        "",
        "| mutation | " + " | ".join(OUTCOMES) + " |",
        "|---" * (len(OUTCOMES) + 1) + "|",
    ]
    for kind in KINDS:
        sub = tally([o for o in outcomes if o.kind == kind])
        if sum(sub.values()):
            lines.append(f"| {kind} | " + " | ".join(str(sub[k]) for k in OUTCOMES) + " |")
    lines += [
        "",
        "By source file:",
        "",
        "| file | cases | " + " | ".join(OUTCOMES) + " |",
        "|---" * (len(OUTCOMES) + 2) + "|",
    ]
    for name in sorted({o.source for o in outcomes}):
        sub_o = [o for o in outcomes if o.source == name]
        sub = tally(sub_o)
        lines.append(
            f"| `{name}` | {len(sub_o)} | " + " | ".join(str(sub[k]) for k in OUTCOMES) + " |"
        )
    bad = [o for o in outcomes if o.outcome in ("silent-wrong", "foreign", "hang")]
    lines += [
        "",
        f"Cases that are not a clean load or a clean error: {len(bad)}"
        + (" (the first 40):" if len(bad) > 40 else ":" if bad else "."),
        "",
    ]
    for o in bad[:40]:
        lines.append(f"- {o.outcome}: `{o.source}` {o.kind} ({o.note}): {o.detail}")
    slow = sorted(outcomes, key=lambda o: -o.seconds)[:5]
    lines += [
        "",
        "Slowest cases (CPU): "
        + "; ".join(f"`{o.source}` {o.kind} {o.seconds:.1f} s" for o in slow),
        "",
        "Silent-wrong is judged from the mutated file's own header, read independently "
        "of the loaders (afmformats' `point count`; the `num-points` of every JPK segment), "
        "and from the calibration bounds of `ehd_pipeline/_calibration.py`.",
    ]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "reports" / "robustness.md"))
    args = ap.parse_args(argv)
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (6 * 2**30, resource.RLIM_INFINITY))
    except (ImportError, ValueError, OSError):
        pass
    sys.path.insert(0, str(ROOT))
    t0 = time.perf_counter()

    def progress(i, out):
        print(f"{i} cases, {tally(out)}", file=sys.stderr, flush=True)

    import logging

    logging.getLogger("tifffile").setLevel(logging.CRITICAL)
    srcs = sources()
    costs = load_costs(srcs)  # cheap files get more cases, every file at least 40
    outcomes = run_cases(
        args.cases, args.seed, srcs, progress=progress, weights=[1.0 / c for c in costs]
    )
    seconds = time.perf_counter() - t0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _provenance import write_report

    path = write_report(
        Path(args.out),
        "Robustness: mutated instrument files and examples",
        report(outcomes, seconds, args.seed),
    )
    (Path(args.out).with_suffix(".json")).write_text(
        json.dumps(
            {
                "tally": tally(outcomes),
                "cases": len(outcomes),
                "seed": args.seed,
                "seconds": round(seconds, 1),
            },
            indent=1,
        )
    )
    print(f"wrote {path}: {tally(outcomes)}")
    return 0 if not math.isnan(seconds) else 1


if __name__ == "__main__":
    sys.exit(main())
