"""Optics11 Chiaro nanoindenter text exports (``.txt``, or a ``.zip`` holding one).

The export is a tab-separated text: a header (``Date``/``Time``, the scan
and X/Y/Z positions in um, ``k (N/m)``, ``Tip radius (um)``, ``Calibration
factor``, ``Device: Chiaro``, ``Software version``, the control mode and
profile, e.g. ``Max load (uN)`` and ``Piezo speed (um/s)``, and the
instrument's own Hertz fit), then the columns ``Time (s)``, ``Load (uN)``,
``Indentation (nm)``, ``Cantilever (nm)``, ``Piezo (nm)``, ``Auxiliary``.
It is read with afmformats' recipe (maker "Optics11 Life", suffix
``.txt``); a ``.zip`` with exactly one such ``.txt`` member is unpacked to
a temporary folder first (the member's size is checked before inflating).

The columns (checked on ``fmt-chiaro-txt_AEBP1_Indentation_002``)
-----------------------------------------------------------------
* ``Piezo`` [nm]: the piezo (cantilever base) position, increasing towards
  the sample (here 65 nm -> 88 um at the peak load, then back).
* ``Cantilever`` [nm]: the cantilever deflection, positive under a
  repulsive load; ``Load`` [uN] = ``k`` x ``Cantilever`` (to the 1 pN the
  load is printed with, i.e. 0.026 nm of deflection at k = 0.019 N/m).
* ``Indentation`` [nm]: **not a height**, but the instrument's own
  indentation depth: max(0, Piezo - Cantilever - c), with c the tip
  displacement at the contact point the Chiaro software chose (to 1e-6
  nm, the printed precision). It is 0 for every point out of contact and
  depends on that contact point, so it carries no height information of
  its own.

afmformats maps Load -> ``force`` (uN -> N), -Piezo -> ``height (piezo)``,
-Indentation -> ``height (measured)`` (nm -> m) and computes ``tip
position`` = -Piezo + Cantilever [m]. Taking its ``height (measured)`` as
our measured height made :meth:`ForceCurve.tip_position` (which prefers a
measured height) equal to the deflection alone out of contact: up to
75.7 um away from afmformats' tip position, and the contact point
meaningless. The loader therefore drops that column (recorded in
``metadata["extra"]["dropped_columns"]``).

What the curves hold
--------------------
* ``height_piezo`` [m] = -Piezo x 1e-9 (away from the sample, our
  convention; equal to afmformats' ``height (piezo)``), and **no**
  ``height_measured``: the analysis (``height: auto``) uses the piezo
  height. ``tip_position()`` = height_piezo + deflection = (-Piezo +
  Load / k) x 1e-9 equals afmformats' ``tip position`` with the same sign
  and zero, to the 0.026 nm the printed load allows.
* ``deflection`` [m] = force / ``k`` (the file's spring constant),
  ``time`` [s], segments 0 (approach, up to and including the maximum
  load) and 1 (retract), as afmformats splits them.
* ``metadata["extra"]["instrument contact tip position"]`` [m]: where the
  Chiaro software put the contact, as a tip position in our convention
  (-c x 1e-9; the indentation column is max(0, that - tip position)),
  so what the dropped column said is kept; absent when the indentation is
  0 throughout.
* afmformats hands over the profile values in the file's units: the loader
  converts ``setpoint`` (``Max load``, uN -> N) and the piezo speeds (um/s
  -> m/s), and drops afmformats' ``z range`` (it is the header's ``Piezo
  position (nm) (Measured)``, not a ramp size; the ramp comes from the
  data). ``metadata["path"]`` and ``sha256`` are those of the file given.
* The export states no deflection sensitivity (the Chiaro's interferometric
  cantilever reads deflection in nm directly): ``sensitivity`` is absent.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ..data import file_sha256
from ..errors import FormatError
from . import _afmformats
from .registry import FormatDescription

__all__ = ["FORMAT", "detect_chiaro", "load_chiaro"]

#: Largest ``.txt`` member unpacked from a ``.zip`` [bytes].
MEMBER_CAP = 512 * 2**20


def _si_metadata(md: dict) -> dict:
    """afmformats' Chiaro metadata in SI units (see the module docstring)."""
    if "setpoint" in md:
        md["setpoint"] = float(md["setpoint"]) * 1e-6  # Max load (uN)
    for key in ("speed approach", "speed retract"):
        if key in md:
            md[key] = float(md[key]) * 1e-6  # Piezo speed (um/s)
    md.pop("z range", None)
    return md


RECIPE = _afmformats.AfmRecipe(
    name="chiaro-txt",
    label="Optics11 Chiaro indentation text export",
    maker="Optics11 Life",
    suffix=".txt",
    fix_metadata=_si_metadata,
    dropped_columns={
        "height (measured)": (
            "the export's 'Indentation (nm)' column (afmformats' height (measured)) is the "
            "instrument's indentation depth past its own contact point (0 out of contact), "
            "not a height: the piezo height is used"
        ),
    },
)

#: afmformats-style metadata key of the instrument's contact (see the module docstring).
CONTACT_KEY = "instrument contact tip position"


def _with_instrument_contact(loader):
    """afmformats' loader, adding the Chiaro's contact point (a tip position [m]) to the metadata.

    In contact, afmformats' ``height (measured)`` (-Indentation) equals its
    ``tip position`` minus the contact tip position; out of contact it is 0.
    """

    def load(path, meta_override=None):
        datasets = loader(path, meta_override=meta_override)
        for dd in datasets if isinstance(datasets, list) else ():
            data = dd.get("data") if isinstance(dd, dict) else None
            if not data or "height (measured)" not in data or "tip position" not in data:
                continue
            ind = np.asarray(data["height (measured)"], dtype=float)
            tip = np.asarray(data["tip position"], dtype=float)
            touch = (ind != 0) & np.isfinite(ind) & np.isfinite(tip)
            if ind.shape == tip.shape and np.any(touch):
                dd["metadata"][CONTACT_KEY] = float(np.median(tip[touch] - ind[touch]))
        return datasets

    return load


def _member(path: Path) -> zipfile.ZipInfo:
    with zipfile.ZipFile(path) as zf:
        infos = [i for i in zf.infolist() if not i.is_dir()]
    if len(infos) != 1 or not infos[0].filename.lower().endswith(".txt"):
        raise FormatError(
            f"a Chiaro .zip must hold exactly one .txt export, it holds "
            f"{[i.filename for i in infos][:5]}",
            path,
        )
    if infos[0].file_size > MEMBER_CAP:
        raise FormatError(
            f"member {infos[0].filename!r} would inflate to {infos[0].file_size} "
            f"bytes (more than {MEMBER_CAP}): not a Chiaro export",
            path,
        )
    return infos[0]


def load_chiaro(path, **overrides) -> list:
    """Load the curve of a Chiaro ``.txt`` export (or a ``.zip`` holding one).

    Parameters
    ----------
    path : str or Path
        The file.
    **overrides
        Metadata in SI units, e.g. ``spring_constant`` [N/m].

    Returns
    -------
    list of ForceCurve
        One curve: approach (segment 0) then retract (segment 1).

    Raises
    ------
    FormatError
        Not a Chiaro export, or a corrupt one.
    """
    path = Path(path)
    loader = _with_instrument_contact(_afmformats.recipe_loader(RECIPE.maker, RECIPE.suffix))
    if not zipfile.is_zipfile(path):
        return _afmformats.load(path, RECIPE, loader, overrides)
    info = _member(path)
    with tempfile.TemporaryDirectory(prefix="ehd-chiaro-") as tmp:
        with zipfile.ZipFile(path) as zf:
            txt = Path(zf.extract(info, tmp))
        curves = _afmformats.load(txt, RECIPE, loader, overrides)
    sha = file_sha256(path)
    out = []
    for c in curves:
        extra = dict(c.metadata.get("extra") or {})
        extra["zip member"] = info.filename
        out.append(c.with_metadata(path=str(path), sha256=sha, extra=extra))
    return out


def _looks_like_chiaro(head: str) -> bool:
    return "Device:\tChiaro" in head or ("Chiaro" in head and "Indentation (nm)" in head)


def detect_chiaro(path) -> bool:
    """True for a Chiaro export, or a zip of one (reads at most 8 kB; never raises)."""
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                infos = [i for i in zf.infolist() if not i.is_dir()]
                if len(infos) != 1 or not infos[0].filename.lower().endswith(".txt"):
                    return False
                with zf.open(infos[0]) as fh:
                    head = fh.read(8192).decode("utf-8", "replace")
        else:
            with open(path, "rb") as fh:
                head = fh.read(8192).decode("utf-8", "replace")
    except (OSError, zipfile.BadZipFile, ValueError, RuntimeError, EOFError, NotImplementedError):
        return False
    return _looks_like_chiaro(head)


FORMAT = FormatDescription(
    name=RECIPE.name,
    label=RECIPE.label,
    suffixes=(".txt", ".zip"),
    detect=detect_chiaro,
    loader=load_chiaro,
    kind="afm",
)
