"""Experiment folders and the per-run analysis the Snakemake workflow calls.

* :mod:`.experiment` -- ``experiment.yaml`` (schema, validation naming the key),
  discovery of experiment folders, runs (groups of files analysed together);
* :mod:`.run` -- :func:`run_analysis`: load -> preprocess -> fit -> results
  file with provenance (the AFM and SFA parts call :mod:`ehd_pipeline.analysis`);
* :mod:`.summary` -- one table of all runs of an experiment.

The ``Snakefile`` at the top of the repository calls these through the ``ehd``
subcommands ``run``, ``report`` and ``summary``.
"""

from .._lazy import lazy_exports

# the analysis chain behind .run is imported on first use
__getattr__, __dir__ = lazy_exports(
    __name__,
    globals(),
    {
        **{
            name: ".experiment"
            for name in (
                "SIDECAR",
                "Experiment",
                "Run",
                "discover_experiments",
                "experiment_schema",
                "load_experiment",
                "validate_experiment",
            )
        },
        **{
            name: ".run" for name in ("RunOutcome", "load_run", "run_analysis", "run_configuration")
        },
    },
)

__all__ = [
    "SIDECAR",
    "Experiment",
    "Run",
    "discover_experiments",
    "experiment_schema",
    "load_experiment",
    "validate_experiment",
    "RunOutcome",
    "load_run",
    "run_analysis",
    "run_configuration",
]
