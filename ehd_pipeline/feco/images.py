"""FECO image stacks: frames from TIFF/PNG files plus their YAML sidecar.

A **frame** is one camera image of the spectrometer output, a 2-D array
``(n_slit, n_px)``: axis 0 (rows) is the position along the spectrometer slit,
axis 1 (columns) the wavelength pixel. A **stack** is ``(n_t, n_slit, n_px)``,
one frame per time step, 8- or 16-bit unsigned greyscale (12-bit cameras
write 16-bit files; say ``bits_per_sample: 12``).

Files
-----
:func:`load_feco_stack` reads

* one multi-page TIFF (one page per frame; memory-mapped, not copied, when the
  file is uncompressed: a 200 x 1024 x 1024 16-bit stack costs no RAM);
* several single-frame TIFF or PNG files (sorted naturally:
  ``frame2.png`` before ``frame10.png``; several multi-page TIFFs are joined
  in that order too);
* a folder of such files (every ``.tif``/``.tiff``/``.png`` in it except the
  sidecar's mercury calibration image; TIFF and PNG must not be mixed).

All frames must have one shape and one dtype. Colour images are refused
unless all their colour channels are equal (then the first is used, and a
constant alpha channel is ignored): FECO needs the camera's raw grey levels.

The sidecar
-----------
The sidecar says what the pixels and frames mean. Unless passed explicitly
(a path or a mapping) it is ``<stem>.feco.yaml`` beside the first image file
(``stack.tif`` -> ``stack.feco.yaml``), else ``feco.yaml`` in that file's
folder. It is YAML, validated against ``ehd_pipeline/feco/sidecar.schema.json``
(unknown keys are errors; an error names the key and the rule). All values are
in SI units (``1e-6`` and ``1.0e-6`` are both read as numbers). Example::

    frame_interval: 0.02            # s between frames (or frame_times: [0.0, 0.02, ...])
    pixel_size: 1.05e-6             # m along the slit per image row, at the sample
    wavelength_axis: x              # x: wavelength along the columns (default); y: along the rows
    calibration:                    # column pixel -> vacuum wavelength
      pairs: [[102.31, 546.075e-9], [719.88, 576.959e-9], [762.40, 579.065e-9]]  # [px, m]
      degree: 1
      # or pairs_nm: [[102.31, 546.075], ...]   (nm)
      # or mercury_image: hg_lamp.tif           (relative to this file's folder)
    reference_frame: -1             # the contact frame (D = 0); negative counts from the end
    centre_row: 512                 # optional: row of the contact centre on the slit
    bits_per_sample: 12             # optional: significant bits (12-bit camera, 16-bit files)
    interferometer:
      model: symmetric              # silver | mica | medium | mica | silver
      medium: water                 # material name or constant refractive index
      mica: mica                    # mica (= mica_gamma) or mica_beta
    metadata:                       # copied into the FilmProfiles
      radius_of_curvature: 0.02     # m
      fluid: water
      viscosity: 8.9e-4             # Pa s
      temperature: 298.15           # K
      materials: mica/mica
      spring_constant: 150.0        # N/m

A soft film in the stack::

    interferometer:
      model: multilayer
      medium: tetradecane
      mica: mica
      silver_thickness: 45.0e-9     # m, each mirror
      films: [{material: pdms, thickness: 2.0e-6}]   # from the mica towards the medium
      film_side: left               # which mica sheet carries the films (left | right)
      mica_fraction_left: 0.5       # share of the total mica thickness in the left sheet
      backing: glass                # behind each silver mirror

Keys (defaults filled in by :func:`read_sidecar`)
~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~
``frame_interval`` [s] | ``frame_times`` [s]
    Exactly one. ``frame_interval > 0``: frame i is at ``i * frame_interval``.
    ``frame_times``: one per frame, strictly increasing.
``pixel_size`` [m/px] (required)
    Slit position per image row at the sample (after transposition).
``wavelength_axis`` (default ``x``)
    ``y`` when the wavelength runs along the image rows: the frames (and a
    mercury calibration image) are transposed (a view, no copy).
``calibration`` (default: none; ``ehd feco --calibration`` can supply it)
    ``{pairs: [[px, m], ...], degree}``, ``{pairs_nm: [[px, nm], ...], degree}``
    or ``{mercury_image: path, degree}``; ``degree`` defaults to 1 (``auto``: the
    degree 1..3 with the smallest leave-one-line-out residual). The
    returned sidecar holds ``mercury_image`` as an absolute path.
``reference_frame`` (default -1)
    Index of the contact frame; must lie in the stack.
``reference_file``, ``reference_file_frame`` (default none, 0)
    The contact frame in a file of its own (TIFF/PNG of the same camera, relative to
    the sidecar's folder; returned absolute); replaces ``reference_frame``.
``reference_check`` (default ``flag``)
    A reference that fails the odd/even contact test: ``flag`` (no thickness is
    reported) or ``warn`` (kept, with a warning).
``polarisation`` (default ``gamma``)
    Which member of beta/gamma doublets an unpolarised image's fringes keep.
``centre_row`` (default null)
    Row of the contact centre; must lie in the frame.
``bits_per_sample`` (default: from the file, else the dtype's 8 or 16)
    Significant bits; sets the saturation level ``2**bits - 1``.
``interferometer`` (default ``{model: symmetric, medium: water, mica: mica}``)
    Materials (``medium``, ``mica``, ``backing``, a film's ``material``): a name, a
    constant index (finite, 1..3), ``{cauchy: [A, B, ...], wavelength_unit}`` or
    ``{table: [[wavelength, index], ...], wavelength_unit}``
    (:mod:`ehd_pipeline.feco.dispersion`); impossible values are errors naming the key.
    ``symmetric``: ``medium`` (default water), ``mica`` (default mica),
    ``silver_thickness`` (45e-9 m; ``null``: ideal mirrors, the textbook
    Israelachvili equation, whose neglect of the silver phase costs ~0.3 % of D),
    ``backing`` (glass).
    ``multilayer``: ``medium`` (required), ``mica`` (mica),
    ``silver_thickness`` (45e-9 m), ``films`` (``[]``; each
    ``{material, thickness [m]}``), ``film_side`` (left),
    ``mica_fraction_left`` (0.5), ``backing`` (glass).
``metadata`` (default ``{}``)
    :class:`~ehd_pipeline.data.FilmProfiles` metadata: ``radius_of_curvature``
    [m], ``fluid``, ``viscosity`` [Pa s], ``temperature`` [K], ``materials``,
    ``layer_thickness`` [m], ``spring_constant`` [N/m].
``description``
    Free text.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .._schema import validate_document
from ..data import file_sha256
from ..errors import CalibrationError, ConfigError, FormatError
from ..io.feco_stack import (
    IMAGE_SUFFIXES,
    SIDECAR_NAME,
    collect_image_paths,
    find_sidecar,
    read_frames,
    read_image_file,
)
from .calibration import WavelengthCalibration, calibration_from_mapping

# the pixels are read in io (ehd_pipeline.io.feco_stack); the old private names stay
_read_image_file = read_image_file
_collect_paths = collect_image_paths
_read_frames = read_frames

__all__ = [
    "IMAGE_SUFFIXES",
    "SIDECAR_NAME",
    "FecoStack",
    "FrameQuality",
    "find_sidecar",
    "load_feco_stack",
    "read_sidecar",
    "sidecar_schema",
]


_INTERFEROMETER_DEFAULTS = {
    "symmetric": {"medium": "water", "mica": "mica", "silver_thickness": 45e-9, "backing": "glass"},
    "multilayer": {
        "mica": "mica",
        "silver_thickness": 45e-9,
        "films": [],
        "film_side": "left",
        "mica_fraction_left": 0.5,
        "backing": "glass",
    },
}


# -- sidecar -------------------------------------------------------------------


@lru_cache(maxsize=1)
def sidecar_schema() -> dict:
    """The JSON schema of the FECO sidecar (a dict)."""
    text = resources.files(__package__).joinpath("sidecar.schema.json").read_text("utf-8")
    return json.loads(text)


def _validate(doc: Any, schema: dict, source) -> None:
    # the sidecar's YAML reader takes 1e-6 as a number: text that reads as one was quoted
    validate_document(
        doc,
        schema,
        source,
        quoted_number=" (a number written in quotes is text: remove the quotes)",
    )


def _validate_calibration_block(block: Any, source) -> None:
    """Check a ``calibration`` block (sidecar key or calibration file)."""
    full = sidecar_schema()
    schema = {"$schema": full["$schema"], "$defs": full["$defs"], "$ref": "#/$defs/calibration"}
    _validate(block, schema, source)


def read_sidecar(path_or_mapping, *, base_dir=None) -> dict:
    """Read and validate a FECO sidecar; return it with the defaults filled in.

    Parameters
    ----------
    path_or_mapping : str, Path or mapping
        The YAML file, or its parsed content.
    base_dir : str or Path, optional
        Folder a relative ``calibration.mercury_image`` is resolved against
        (default: the sidecar's folder; for a mapping the current directory).

    Returns
    -------
    dict
        A new dict (SI units) with every key of the module docstring's table
        present (``None`` where there is no default), ``mercury_image`` made
        absolute.

    Raises
    ------
    ConfigError
        Missing file, invalid YAML, a schema violation (naming the key and the
        rule), or ``frame_times`` not strictly increasing.
    """

    if isinstance(path_or_mapping, Mapping):
        doc = copy.deepcopy(dict(path_or_mapping))
        source = "sidecar"
        folder = Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        path = Path(path_or_mapping)
        source = str(path)
        if not path.is_file():
            raise ConfigError(f"{path}: sidecar not found; check the path")
        from .._yaml import read_yaml

        doc = read_yaml(path)  # the project's reader: aliases, duplicate keys, depth refused
        if doc is None:
            doc = {}
        if not isinstance(doc, dict):
            raise ConfigError(f"{path}: the sidecar must be a YAML mapping (key: value lines)")
        folder = Path(base_dir) if base_dir is not None else path.parent
    _validate(doc, sidecar_schema(), source)
    if "frame_times" in doc:
        t = np.asarray(doc["frame_times"], dtype=np.float64)
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise ConfigError(
                f"{source}: frame_times must be strictly increasing "
                f"(entry {k}: {t[k]:g} s after {t[k - 1]:g} s)"
            )
        if not np.all(np.isfinite(t)):
            raise ConfigError(f"{source}: frame_times must be finite")
    out = dict(doc)
    out.setdefault("wavelength_axis", "x")
    out.setdefault("reference_frame", -1)
    out.setdefault("centre_row", None)
    out.setdefault("bits_per_sample", None)
    out.setdefault("calibration", None)
    out.setdefault("metadata", {})
    out.setdefault("frame_interval", None)
    out.setdefault("frame_times", None)
    if out.get("reference_file"):
        rp = Path(out["reference_file"]).expanduser()
        out["reference_file"] = str((rp if rp.is_absolute() else folder / rp).resolve())
    cal = out["calibration"]
    if cal is not None:
        cal = dict(cal)
        cal.setdefault("degree", 1)
        if "mercury_image" in cal:
            p = Path(cal["mercury_image"]).expanduser()
            cal["mercury_image"] = str((p if p.is_absolute() else folder / p).resolve())
        out["calibration"] = cal
    inter = dict(out.get("interferometer") or {"model": "symmetric"})
    for key, value in _INTERFEROMETER_DEFAULTS[inter["model"]].items():
        inter.setdefault(key, copy.deepcopy(value))
    if "films" in inter:
        inter["films"] = [dict(f) for f in inter["films"]]
    from .dispersion import index_from_config

    for key in ("medium", "mica", "backing"):  # impossible indices fail here, named
        if key in inter:
            try:
                index_from_config(inter[key], f"interferometer.{key}")
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
    for i, f in enumerate(inter.get("films") or ()):
        try:
            index_from_config(f.get("material"), f"interferometer.films[{i}].material")
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        d = f.get("thickness")
        if not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0):
            raise ConfigError(
                f"{source}: interferometer.films[{i}].thickness must be a finite "
                f"thickness >= 0 [m], got {d!r}"
            )
    st = inter.get("silver_thickness")
    if st is not None and not (math.isfinite(st) and 0 < st < 1e-6):
        raise ConfigError(
            f"{source}: interferometer.silver_thickness must be a finite thickness "
            f"in (0, 1 um) [m], got {st!r}"
        )
    out["interferometer"] = inter
    return out


# -- the stack ---------------------------------------------------------------------


@dataclass(frozen=True)
class FrameQuality:
    """Quality flags of one frame (see :meth:`FecoStack.quality`).

    Attributes
    ----------
    index : int
        Frame index (as given, may be negative).
    minimum, maximum : float
        Extreme pixel values [counts].
    noise : float
        Robust (MAD) sigma of the differences of neighbouring pixels / sqrt 2
        (the smaller of the estimates along rows and along columns), the
        pixel noise [counts].
    contrast : float
        99.9th minus 0.1th percentile of the pixel values [counts].
    blank : bool
        ``contrast < max(min_contrast, blank_snr * noise)``: nothing above the
        dark noise (shutter closed, lamp off, lost frame).
    saturated_fraction : float
        Fraction of the pixels at (or above) ``2**bit_depth - 1``.
    saturated : bool
        ``saturated_fraction > max_saturated``.
    above_bit_depth : bool
        Some pixel exceeds ``2**bit_depth - 1`` (``bits_per_sample`` too small).
    """

    index: int
    minimum: float
    maximum: float
    noise: float
    contrast: float
    blank: bool
    saturated_fraction: float
    saturated: bool
    above_bit_depth: bool

    @property
    def ok(self) -> bool:
        """True when the frame is neither blank nor saturated nor out of range."""
        return not (self.blank or self.saturated or self.above_bit_depth)

    @property
    def reason(self) -> str:
        """ "" when :attr:`ok`, else a short reason (``"blank"``, ``"saturated: ..."``)."""
        if self.blank:
            return "blank"
        if self.above_bit_depth:
            return "values above the bit depth: check bits_per_sample"
        if self.saturated:
            return f"saturated: {100 * self.saturated_fraction:.2g}% of the pixels"
        return ""


@dataclass(frozen=True, eq=False)
class FecoStack:
    """A FECO image stack with its sidecar (SI units).

    Attributes
    ----------
    frames : ndarray, shape (n_t, n_slit, n_px)
        uint8 or uint16 counts, read-only (a memory map of the file where
        possible; a transposed view for ``wavelength_axis: y``).
    times : ndarray, shape (n_t,)
        Frame times [s], strictly increasing.
    pixel_size : float
        Slit position per row at the sample [m/px].
    bit_depth : int
        Significant bits (8, 16, or ``bits_per_sample`` / the TIFF's, e.g. 12).
    sources : tuple of str
        The image files, in frame order.
    sha256 : tuple of str
        SHA-256 of each source file.
    sidecar : mapping
        The validated sidecar with defaults (:func:`read_sidecar`), read-only.
    calibration : WavelengthCalibration or None
        From the sidecar's ``calibration`` block, if any.
    sidecar_path : str or None
        The sidecar file (None when given as a mapping).
    """

    frames: np.ndarray
    times: np.ndarray
    pixel_size: float
    bit_depth: int
    sources: tuple
    sha256: tuple
    sidecar: Mapping[str, Any]
    calibration: WavelengthCalibration | None = None
    sidecar_path: str | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.frames.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def saturation_value(self) -> int:
        """Largest count the camera can record, ``2**bit_depth - 1``."""
        return (1 << self.bit_depth) - 1

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` (negative from the end) as a new float64 array (n_slit, n_px)."""
        return np.array(self.frames[i], dtype=np.float64)

    def quality(
        self,
        i: int,
        *,
        blank_snr: float = 10.0,
        min_contrast: float = 4.0,
        max_saturated: float = 1e-3,
    ) -> FrameQuality:
        """Blank / saturation flags of frame ``i``.

        Parameters
        ----------
        i : int
            Frame index.
        blank_snr : float
            A frame whose contrast is below ``blank_snr`` noise sigmas is blank.
        min_contrast : float
            ... or below this many counts (noise-free or 8-bit-quantised frames).
        max_saturated : float
            Largest acceptable fraction of saturated pixels.

        Notes
        -----
        Noise and percentiles are computed on at most ~256 evenly spaced rows
        (a few ms per megapixel frame); extremes and saturation on all pixels.
        """
        f = self.frames[i]
        n_rows = f.shape[0]
        rows = np.arange(0, n_rows, max(1, n_rows // 256))
        sub = np.asarray(f[rows], dtype=np.float32)
        noise = _mad_sigma(np.diff(sub, axis=1))
        if n_rows > 1:  # fringes run along the slit: differences between rows see less of them
            below = np.minimum(rows + 1, n_rows - 1)
            below[rows == n_rows - 1] = n_rows - 2
            noise = min(noise, _mad_sigma(np.asarray(f[below], dtype=np.float32) - sub))
        lo, hi = np.percentile(sub, [0.1, 99.9])
        contrast = float(hi - lo)
        sat = self.saturation_value
        mn, mx = int(f.min()), int(f.max())
        frac = float(np.count_nonzero(f >= sat)) / f.size
        return FrameQuality(
            index=int(i),
            minimum=float(mn),
            maximum=float(mx),
            noise=noise,
            contrast=contrast,
            blank=bool(contrast < max(min_contrast, blank_snr * noise)),
            saturated_fraction=frac,
            saturated=bool(frac > max_saturated),
            above_bit_depth=bool(mx > sat),
        )

    def wavelengths(self) -> np.ndarray:
        """Vacuum wavelength [m] of each column (needs a calibration)."""
        if self.calibration is None:
            raise CalibrationError(
                "the stack has no wavelength calibration; add a 'calibration' "
                "block to the sidecar or give one (ehd feco --calibration)"
            )
        return self.calibration(np.arange(self.frames.shape[2], dtype=np.float64))


def _mad_sigma(d: np.ndarray) -> float:
    """Noise sigma from differences of neighbouring pixels (robust: MAD / sqrt 2)."""
    d = d.ravel()
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)


def load_feco_stack(paths, sidecar=None) -> FecoStack:
    """Read a FECO image stack and its sidecar.

    Parameters
    ----------
    paths : str, Path or sequence of them
        One multi-page TIFF, several single-frame TIFF/PNG files (sorted
        naturally), or one folder of them (see the module docstring).
    sidecar : str, Path, mapping or None
        The sidecar file or its content; None: ``<stem>.feco.yaml`` beside the
        first file, else ``feco.yaml`` in its folder. A relative
        ``mercury_image`` of a mapping is resolved against the first file's folder.

    Returns
    -------
    FecoStack

    Raises
    ------
    FormatError
        Missing or unreadable files, colour images, frames of different shape
        or dtype (naming the file), pixels that are not 8/16-bit unsigned.
    ConfigError
        No sidecar, or an invalid one (naming the key); ``frame_times`` not one
        per frame, ``reference_frame`` / ``centre_row`` outside the stack,
        ``bits_per_sample`` above the files' bit depth.
    CalibrationError
        The sidecar's calibration cannot be made, or has points outside the
        frame's columns, or is not monotonic over them.
    """
    files, from_folder = _collect_paths(paths)
    sidecar_path = None
    if sidecar is None:
        sidecar_path = find_sidecar(files[0])
        side = read_sidecar(sidecar_path)
    elif isinstance(sidecar, Mapping):
        side = read_sidecar(sidecar, base_dir=files[0].parent)
    else:
        sidecar_path = Path(sidecar)
        side = read_sidecar(sidecar_path)
    source = str(sidecar_path) if sidecar_path is not None else "sidecar"
    cal_block = side["calibration"]
    if from_folder and cal_block and "mercury_image" in cal_block:
        hg = Path(cal_block["mercury_image"])
        files = [f for f in files if f.resolve() != hg]
        if not files:
            raise FormatError("the folder holds only the mercury calibration image", hg.parent)

    frames, file_bits = _read_frames(files)
    container = frames.dtype.itemsize * 8
    if side["wavelength_axis"] == "y":
        frames = frames.transpose(0, 2, 1)
    if not isinstance(frames, np.memmap) or frames.flags.writeable:
        frames = frames.view()
        frames.setflags(write=False)
    n_t, n_slit, n_px = frames.shape

    bits = side["bits_per_sample"]
    if bits is None:
        bits = file_bits if 0 < file_bits < container else container
    elif bits > container:
        raise ConfigError(
            f"{source}: bits_per_sample: {bits} exceeds the files' {container}-bit pixels"
        )

    if side["frame_times"] is not None:
        times = np.asarray(side["frame_times"], dtype=np.float64)
        if times.size != n_t:
            raise ConfigError(
                f"{source}: frame_times has {times.size} entries but the stack has "
                f"{n_t} frames ({len(files)} file(s)); give one time per frame"
            )
    else:
        times = np.arange(n_t, dtype=np.float64) * float(side["frame_interval"])
    times.setflags(write=False)

    ref = side["reference_frame"]
    if not -n_t <= ref < n_t:
        raise ConfigError(
            f"{source}: reference_frame: {ref} is outside the stack of {n_t} frames "
            f"(use 0..{n_t - 1}, or -1 for the last)"
        )
    row = side["centre_row"]
    if row is not None and row >= n_slit:
        raise ConfigError(
            f"{source}: centre_row: {row} is outside the frame's {n_slit} rows "
            "(after wavelength_axis transposition)"
        )

    calibration = None
    if cal_block is not None:
        calibration = calibration_from_mapping(
            cal_block,
            base_dir=Path(source).parent if sidecar_path else files[0].parent,
            source=f"{source}: calibration",
            wavelength_axis=side["wavelength_axis"],
        )
        _check_calibration(calibration, n_px, source)

    return FecoStack(
        frames=frames,
        times=times,
        pixel_size=float(side["pixel_size"]),
        bit_depth=int(bits),
        sources=tuple(str(f) for f in files),
        sha256=tuple(file_sha256(f) for f in files),
        sidecar=MappingProxyType(side),
        calibration=calibration,
        sidecar_path=None if sidecar_path is None else str(sidecar_path),
    )


def _check_calibration(cal: WavelengthCalibration, n_px: int, source: str) -> None:
    outside = cal.pixels[(cal.pixels < -0.5) | (cal.pixels > n_px - 0.5)]
    if outside.size:
        raise CalibrationError(
            f"{source}: calibration point(s) at pixel {', '.join(f'{p:g}' for p in outside)} lie "
            f"outside the frame's {n_px} columns; check the pairs and wavelength_axis"
        )
    slope = cal.derivative(np.linspace(0.0, n_px - 1.0, 257))
    if not (np.all(slope > 0) or np.all(slope < 0)):
        raise CalibrationError(
            f"{source}: the degree-{cal.degree} calibration is not monotonic over the frame's "
            f"{n_px} columns; lower calibration.degree or add points near the edges"
        )
