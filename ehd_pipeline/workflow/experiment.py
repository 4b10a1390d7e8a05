"""Experiment folders and their sidecar ``experiment.yaml``.

An **experiment folder** holds the raw instrument files of one experiment and
one ``experiment.yaml`` that says what they are and what to do with them.
The file is validated against the JSON schema
``ehd_pipeline/workflow/experiment.schema.json``; an error names the key
(``runs.fast.files: [] should be non-empty``) and the file. All values are in
SI units. Example::

    name: silica-silica in 1 mM NaCl
    instrument: afm                    # afm | sfa
    probe: {radius: 5.0e-6}            # m (SFA: radius of curvature)
    fluid: {viscosity: 8.9e-4, temperature: 298.15,
            electrolyte_concentration: 1.0}   # Pa s, K, mol/m^3 (1 mM)
    wall: {material: silica wafer, model: rigid}
    metadata: {spring_constant: 0.12}  # overrides for files lacking them
    analysis:
      models: [drainage+dlvo]
      free: [hamaker_constant, debye_length, surface_potential_1]
      fixed: {slip_length: 0.0}
      fit_range: {min: 1.0e-9, max: 300.0e-9}
      contact_methods: [constant_compliance, baseline_deviation]
    runs:
      velocities:                      # one run = files analysed together
        files: ["curve_v*.txt"]        # globs relative to the folder

Keys
----
``instrument`` (required)
    ``afm`` (force curves) or ``sfa`` (FECO film profiles).
``probe.radius`` (required) [m]
    Colloid-probe radius, or the SFA radius of curvature.
``fluid``: ``viscosity`` [Pa s] (needed by the models with drainage, the EHD solver and
    the dynamic model; an indentation fit needs no fluid),
    ``temperature`` [K], ``electrolyte_concentration`` [mol/m^3] (the
    Debye length follows from it when not fitted), ``relative_permittivity``.
``wall``
    ``material`` (free text) and the model for EHD analyses: ``model``
    (rigid, half_space, layer), ``youngs_modulus`` [Pa], ``poisson_ratio``,
    ``thickness`` [m], ``retardation_time`` [s] (nominal or starting values).
``metadata``
    Overrides passed to :func:`ehd_pipeline.load` for every file of the
    experiment (``spring_constant`` [N/m], ``sensitivity`` [m/V], ...).
``analysis``
    ``models`` (list, e.g. ``drainage+dlvo``, ``ehd``), ``free`` (names),
    ``fixed`` / ``initial`` (name -> value), ``fit_range`` (``min``/``max``
    separation [m]), ``contact_methods``, ``preprocessing`` (stage list),
    ``segment``, ``edl_model``, ``slip``, ``times`` (SFA), ``grid_points``
    (EHD fits: solver grid nodes, default 48). An ``ehd`` run with curves at
    two or more speeds also gets one global fit (shared modulus and zero).
``runs`` (required)
    Run name -> ``files`` (paths or globs, relative to the folder; each must
    match at least one file), optional ``description`` and an ``analysis``
    block that updates the experiment's one key by key.
"""

from __future__ import annotations

import glob
import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from .._schema import validate_document
from .._yaml import read_yaml
from ..errors import ConfigError

__all__ = [
    "SIDECAR",
    "Experiment",
    "Run",
    "experiment_schema",
    "validate_experiment",
    "load_experiment",
    "discover_experiments",
]

#: Name of the sidecar file that marks an experiment folder.
SIDECAR = "experiment.yaml"


@lru_cache(maxsize=1)
def experiment_schema() -> dict:
    """The JSON schema of ``experiment.yaml`` (a dict)."""
    text = resources.files(__package__).joinpath("experiment.schema.json").read_text("utf-8")
    return json.loads(text)


def _run_name_error(error, where) -> str | None:
    if error.validator == "propertyNames" or "propertyNames" in error.schema_path:
        return (
            f"{where}: run name {error.instance!r} is not allowed (letters, digits, "
            "'_', '.', '-'; starting with a letter or digit)"
        )
    return None


def validate_experiment(doc: Any, source="experiment.yaml") -> dict:
    """Check a parsed ``experiment.yaml`` against the schema.

    Parameters
    ----------
    doc : object
        The parsed YAML document.
    source : str or Path
        Named in the error message.

    Returns
    -------
    dict
        ``doc`` (unchanged) when it is valid.

    Raises
    ------
    ConfigError
        Naming the file, the key and the rule broken (all errors, one per line,
        the most specific first).
    """
    _refuse_non_finite(doc, source)  # NaN passes every bound of a JSON schema
    validate_document(
        doc,
        experiment_schema(),
        source,
        special=_run_name_error,
        quoted_number=" (a number written in quotes is text: remove the quotes)",
    )
    return doc


def _refuse_non_finite(doc: Any, source, where: str = "") -> None:
    """Raise ConfigError naming the key of the first NaN or infinite number in ``doc``."""
    if isinstance(doc, float) and not math.isfinite(doc):
        raise ConfigError(
            f"{source}: {where or '(top level)'}: {doc!r} is not a finite number "
            "(NaN and infinity are refused: write a number)"
        )
    if isinstance(doc, Mapping):
        for key, value in doc.items():
            _refuse_non_finite(value, source, f"{where}.{key}" if where else str(key))
    elif isinstance(doc, (list, tuple)):
        for i, value in enumerate(doc):
            _refuse_non_finite(value, source, f"{where}[{i}]")


def _merge_analysis(base: Mapping, override: Mapping | None) -> dict:
    out = {k: v for k, v in base.items()}
    for key, value in (override or {}).items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            merged = dict(out[key])
            merged.update(value)
            out[key] = merged
        else:
            out[key] = value
    return out


@dataclass(frozen=True)
class Run:
    """One run of an experiment: files analysed together.

    Attributes
    ----------
    name : str
    files : tuple of Path
        The files (absolute paths inside the experiment folder, sorted, one per
        target file); a file may be a symlink to data outside the folder.
    patterns : tuple of str
        As written in ``experiment.yaml``.
    analysis : mapping
        The experiment's ``analysis`` updated by the run's own.
    description : str
    """

    name: str
    files: tuple
    patterns: tuple
    analysis: Mapping[str, Any]
    description: str = ""

    def companion_files(self) -> tuple:
        """Files read together with the run's files, that exist (absolute, sorted).

        The SFA time series beside a profile file or FECO stack
        (``<stem>.series<suffix>``, ``<stem>.series.csv``), a FECO stack's sidecar
        (``<stem>.feco.yaml`` or ``feco.yaml``) and the mercury calibration image it
        names: the workflow lists them as inputs, so that changing one re-runs the run.
        """
        out = set()
        for f in self.files:
            f = Path(f)
            for c in (
                f.with_name(f"{f.stem}.series{f.suffix}"),
                f.with_name(f"{f.stem}.series.csv"),
                f.with_name(f"{f.stem}.feco.yaml"),
                f.parent / "feco.yaml",
            ):
                if c.is_file() and c != f:
                    out.add(c.resolve())
            sidecars = [
                c
                for c in (f.with_name(f"{f.stem}.feco.yaml"), f.parent / "feco.yaml")
                if c.is_file()
            ]
            if sidecars:
                try:
                    doc = read_yaml(sidecars[0]) or {}
                    hg = (doc.get("calibration") or {}).get("mercury_image")
                except Exception:  # noqa: BLE001 - a broken sidecar fails its run, not this
                    hg = None
                if isinstance(hg, str) and (sidecars[0].parent / hg).is_file():
                    out.add((sidecars[0].parent / hg).resolve())
        return tuple(sorted(out))


@dataclass(frozen=True, eq=False)
class Experiment:
    """A validated experiment folder.

    Attributes
    ----------
    folder : Path
        The folder (absolute).
    config : mapping
        The validated content of ``experiment.yaml``.
    runs : mapping of str to Run
        In the order of the file.
    ident : str
        Identifier of the experiment, the folder relative to the root it was
        discovered under (POSIX path); the folder name otherwise.
    """

    folder: Path
    config: Mapping[str, Any]
    runs: Mapping[str, Run] = field(repr=False)
    ident: str = ""

    @property
    def sidecar(self) -> Path:
        return self.folder / SIDECAR

    @property
    def name(self) -> str:
        return self.config.get("name", self.folder.name)

    @property
    def instrument(self) -> str:
        return self.config["instrument"]

    @property
    def metadata_overrides(self) -> dict:
        """Metadata overrides for :func:`ehd_pipeline.load` (SI units)."""
        return dict(self.config.get("metadata", {}))

    def run(self, name: str) -> Run:
        try:
            return self.runs[name]
        except KeyError:
            raise ConfigError(
                f"{self.sidecar}: no run named {name!r} under 'runs'; runs: {', '.join(self.runs)}"
            ) from None


def _resolve_files(folder: Path, name: str, patterns, sidecar) -> tuple:
    files = []
    for i, pattern in enumerate(patterns):
        if Path(pattern).is_absolute() or ".." in Path(pattern).parts:
            raise ConfigError(
                f"{sidecar}: runs.{name}.files[{i}]: {pattern!r} must be relative "
                "to the experiment folder and stay inside it"
            )
        matches = sorted(
            p
            for p in (Path(m) for m in glob.glob(str(folder / pattern)))
            if p.is_file() and p.name != SIDECAR
        )
        if not matches:
            raise ConfigError(
                f"{sidecar}: runs.{name}.files[{i}]: {pattern!r} matches no file in {folder}"
            )
        # the path inside the folder, not resolved: a symlink to data elsewhere keeps its
        # name in the folder (provenance records the target as well)
        files.extend(folder / m.relative_to(folder) for m in matches)
    unique = {}
    for f in files:  # two links to one file are one input
        unique.setdefault(f.resolve(), f)
    return tuple(unique.values())


def load_experiment(folder, root=None) -> Experiment:
    """Read and validate ``folder/experiment.yaml`` and resolve its runs.

    Parameters
    ----------
    folder : str or Path
        The experiment folder (or its ``experiment.yaml``).
    root : str or Path, optional
        The folder experiments are discovered under; sets :attr:`Experiment.ident`.

    Raises
    ------
    ConfigError
        No sidecar, invalid YAML, a schema violation (naming the key), or a run
        whose pattern matches no file.
    """
    folder = Path(folder)
    if folder.name == SIDECAR:
        folder = folder.parent
    folder = folder.resolve()
    sidecar = folder / SIDECAR
    if not sidecar.is_file():
        raise ConfigError(
            f"{folder}: not an experiment folder (no {SIDECAR}); "
            "see the README section 'Experiment folders'"
        )
    doc = read_yaml(sidecar, finite=True)  # aliases, duplicate keys, NaN/inf refused
    if doc is None:
        doc = {}
    validate_experiment(doc, sidecar)
    base = doc.get("analysis", {})
    runs = {}
    for name, spec in doc["runs"].items():
        runs[name] = Run(
            name=name,
            files=_resolve_files(folder, name, spec["files"], sidecar),
            patterns=tuple(spec["files"]),
            analysis=MappingProxyType(_merge_analysis(base, spec.get("analysis"))),
            description=spec.get("description", ""),
        )
    if root is not None:
        try:
            ident = folder.relative_to(Path(root).resolve()).as_posix()
        except ValueError:
            ident = folder.name
    else:
        ident = folder.name
    return Experiment(
        folder=folder,
        config=MappingProxyType({"fluid": {}, **doc}),
        runs=MappingProxyType(runs),
        ident=ident or folder.name,
    )


def discover_experiments(root) -> list[Path]:
    """Experiment folders under ``root`` (any depth), sorted.

    A folder is an experiment folder when it holds ``experiment.yaml``;
    folders whose name starts with ``.`` or ``_`` are skipped.
    """
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"{root}: the experiments root is not a folder")
    found = []
    for sidecar in sorted(root.rglob(SIDECAR)):
        rel = sidecar.parent.relative_to(root).parts
        if any(p.startswith((".", "_")) for p in rel):
            continue
        found.append(sidecar.parent)
    return found
