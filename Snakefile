# The ehd_pipeline workflow: every experiment folder under config["root"] (default
# raw_examples/) -> one HDF5 results file and one PDF report per run -> a summary table
# (CSV + PDF) per experiment. The rules are thin: each calls an `ehd` subcommand
# (ehd run / ehd report / ehd summary), and the logic lives in ehd_pipeline.workflow and
# ehd_pipeline.report. See the README section "The workflow".
#
#   snakemake -j 2                      # everything on raw_examples/
#   snakemake -j 2 --config root=DIR    # your own experiments
#   snakemake -j 2 --keep-going         # a broken run does not stop the others
import re
import shlex
import sys
from pathlib import Path

from snakemake.utils import validate

from ehd_pipeline.errors import EhdError
from ehd_pipeline.workflow import discover_experiments, load_experiment
from ehd_pipeline.workflow._resume import clear_stale_lock


configfile: "config/config.yaml"


validate(config, "config/config.schema.yaml")

ROOT = Path(config["root"])
RESULTS = config["results"]
REPORTS = config["reports"]
LOGS = config["logs"]
# the `ehd` of the Python that runs snakemake (works without an activated venv)
EHD = f"{shlex.quote(sys.executable)} -m ehd_pipeline.cli"

# a run killed outright (SIGKILL) left its lock: remove it when that process is gone, so that a
# plain rerun resumes (profiles/default sets rerun-incomplete for the jobs it left incomplete)
_resumed = clear_stale_lock()
if _resumed:
    print(f"ehd workflow: {_resumed}", file=sys.stderr)

EXPERIMENTS = {}  # identifier -> Experiment
BROKEN = {}  # identifier -> folder whose experiment.yaml is invalid (its summary job fails)
for folder in discover_experiments(ROOT):
    ident = folder.relative_to(ROOT).as_posix()
    if config.get("experiments") and ident not in config["experiments"]:
        continue
    try:
        EXPERIMENTS[ident] = load_experiment(folder, root=ROOT)
    except Exception as exc:  # noqa: BLE001 - one broken experiment must not stop the others
        kind = "" if isinstance(exc, EhdError) else f"{type(exc).__name__}: "
        print(f"ehd workflow: {folder}: skipped, {kind}{exc}", file=sys.stderr)
        BROKEN[ident] = folder
unknown = sorted(set(config.get("experiments", [])) - set(EXPERIMENTS) - set(BROKEN))
if unknown:
    raise ValueError(f"config 'experiments': no experiment folder {unknown} under {ROOT}")

IDENTS = sorted(set(EXPERIMENTS) | set(BROKEN))


def _alternatives(names):
    return "|".join(re.escape(n) for n in names) if names else "(?!)"


wildcard_constraints:
    experiment=_alternatives(IDENTS),
    run="[A-Za-z0-9][A-Za-z0-9_.-]*",


def run_results(wc):
    exp = EXPERIMENTS.get(wc.experiment)
    runs = exp.runs if exp is not None else {}
    return [f"{RESULTS}/{wc.experiment}/runs/{r}.h5" for r in runs]


def _rel(p):
    return str(p.relative_to(Path.cwd().resolve())) if p.is_relative_to(Path.cwd().resolve()) \
        else str(p)


def run_inputs(wc):
    # the run's files, the files read with them (series, FECO sidecar and calibration
    # image: a change re-runs the run) and the experiment's sidecar
    run = EXPERIMENTS[wc.experiment].run(wc.run)
    return {"files": [_rel(p) for p in run.files],
            "companions": [_rel(p) for p in run.companion_files()],
            "sidecar": str(ROOT / wc.experiment / "experiment.yaml")}


rule all:
    input:
        [f"{RESULTS}/{e}/summary.csv" for e in IDENTS],
        [f"{REPORTS}/{e}/summary.pdf" for e in IDENTS],
        [f"{REPORTS}/{e}/runs/{r}.pdf" for e, x in EXPERIMENTS.items() for r in x.runs],
        # the run results are products too: a deleted one is made again (then its report)
        [f"{RESULTS}/{e}/runs/{r}.h5" for e, x in EXPERIMENTS.items() for r in x.runs],
    default_target: True


rule analyse:
    input:
        unpack(run_inputs),
    output:
        f"{RESULTS}/{{experiment}}/runs/{{run}}.h5",
    log:
        f"{LOGS}/{{experiment}}/{{run}}.analyse.log",
    message:
        "load -> preprocess -> fit: run {wildcards.run} of {wildcards.experiment}"
    params:
        folder=lambda wc: str(ROOT / wc.experiment),
        root=str(ROOT),
    shell:
        EHD + " run {params.folder:q} {wildcards.run:q} --root {params.root:q}"
        " -o {output:q} --force > {log:q} 2>&1"


rule report:
    input:
        f"{RESULTS}/{{experiment}}/runs/{{run}}.h5",
    output:
        f"{REPORTS}/{{experiment}}/runs/{{run}}.pdf",
    log:
        f"{LOGS}/{{experiment}}/{{run}}.report.log",
    message:
        "PDF report of run {wildcards.run} of {wildcards.experiment}"
    shell:
        EHD + " report {input:q} -o {output:q} > {log:q} 2>&1"


rule summary:
    input:
        run_results,
    output:
        csv=f"{RESULTS}/{{experiment}}/summary.csv",
        pdf=f"{REPORTS}/{{experiment}}/summary.pdf",
    log:
        f"{LOGS}/{{experiment}}/summary.log",
    message:
        "summary table of experiment {wildcards.experiment}"
    params:
        folder=lambda wc: str(ROOT / wc.experiment),
    shell:
        "(" + EHD + " run {params.folder:q} --list && "
        + EHD + " summary {input:q} -o {output.csv:q} --pdf {output.pdf:q}) > {log:q} 2>&1"
