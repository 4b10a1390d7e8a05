"""FECO spectrometer image stacks: the pixels (TIFF / PNG frames) and where the sidecar is.

io reads pixels, :mod:`ehd_pipeline.feco` traces: this module only finds and reads the
frames of a stack (one multi-page TIFF, memory-mapped when uncompressed; several
single-frame TIFF/PNG files, naturally sorted; a folder of them) and finds its sidecar
(``<stem>.feco.yaml`` beside the first file, else ``feco.yaml`` in its folder). It
imports nothing from :mod:`ehd_pipeline.feco`. The sidecar's meaning, the stack object
and the tracing are :mod:`ehd_pipeline.feco` (``feco.images.load_feco_stack``,
``feco.trace_stack``); ``ehd_pipeline.load(stack.tif)`` reaches the tracing through
the format ``feco-stack`` that :mod:`ehd_pipeline.feco._format` registers
(:data:`ehd_pipeline.io.registry.FORMAT_MODULES`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import ConfigError, FormatError

__all__ = [
    "SIDECAR_NAME",
    "IMAGE_SUFFIXES",
    "TIFF_SIGNATURES",
    "find_sidecar",
    "detect_feco",
    "read_image_file",
    "collect_image_paths",
    "read_frames",
]

#: Folder-wide sidecar name (the per-file one is ``<stem>.feco.yaml``).
SIDECAR_NAME = "feco.yaml"
#: File suffixes read as frames.
IMAGE_SUFFIXES = (".tif", ".tiff", ".png")
#: The four TIFF / BigTIFF signatures.
TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


def detect_feco(path) -> bool:
    """True for a TIFF file with a findable FECO sidecar (never raises)."""
    try:
        with open(path, "rb") as fh:
            if fh.read(4) not in TIFF_SIGNATURES:
                return False
        find_sidecar(path)
        return True
    except Exception:  # noqa: BLE001 - a detector must never raise
        return False


def find_sidecar(first_file) -> Path:
    """The sidecar of a stack whose first file is ``first_file``.

    ``<stem>.feco.yaml`` beside it, else ``feco.yaml`` in its folder.

    Raises
    ------
    ConfigError
        Neither exists (the message names both places and what the file needs).
    """
    first = Path(first_file)
    candidates = (first.with_name(first.stem + ".feco.yaml"), first.parent / SIDECAR_NAME)
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError(
        f"no sidecar for {first}: looked for {candidates[0]} and {candidates[1]}; write one of "
        "them (YAML) with at least pixel_size [m/px] and frame_interval [s] or frame_times [s], "
        "e.g. 'pixel_size: 1.0e-6' and 'frame_interval: 0.02' (format: ehd_pipeline.feco.images "
        "or the README), or pass the sidecar explicitly"
    )


def _natural_key(path: Path):
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", str(path))]


def _grey_from_channels(data: np.ndarray, path: Path, hint: str = "") -> np.ndarray:
    """(..., channels) -> (...) when all colour channels are equal, else FormatError."""
    n_ch = data.shape[-1]
    colour = data[..., : (1 if n_ch <= 2 else 3)]
    alpha = data[..., -1] if n_ch in (2, 4) else None
    if alpha is not None and alpha.size and np.any(alpha != alpha.flat[0]):
        raise FormatError(
            "image has a varying alpha (transparency) channel; FECO frames must be "
            f"plain greyscale images{hint}",
            path,
        )
    if not np.all(colour == colour[..., :1]):
        raise FormatError(
            "colour image (its red, green and blue channels differ); FECO frames must be the "
            "camera's greyscale intensities: save the raw monochrome frames (a converted colour "
            f"image mixes the channels' different spectral responses){hint}",
            path,
        )
    return np.ascontiguousarray(colour[..., 0])


def _read_tiff(path: Path):
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            axes, dtype = series.axes, series.dtype
            bits = int(tif.pages[0].bitspersample)
            samples = np.moveaxis(series.asarray(), axes.index("S"), -1) if "S" in axes else None
    except (tifffile.TiffFileError, ValueError, OSError, IndexError) as exc:
        raise FormatError(f"not a readable TIFF ({exc})", path) from None
    if samples is not None:
        return _grey_from_channels(
            samples,
            path,
            hint="; a stack of 3 or 4 frames written by tifffile without "
            "photometric='minisblack' is stored as one RGB(A) image: rewrite it with "
            "photometric='minisblack'",
        ), bits
    if np.dtype(dtype) not in (np.uint8, np.uint16):
        return tifffile.imread(path, series=0), bits  # refused by the caller, naming the dtype
    try:
        data = tifffile.memmap(path, series=0, mode="r")
    except (ValueError, OSError):  # compressed or scattered: read it
        try:
            data = tifffile.imread(path, series=0)
        except (tifffile.TiffFileError, ValueError, OSError) as exc:
            raise FormatError(f"could not decode the TIFF image data ({exc})", path) from None
    return data, bits


def _read_png(path: Path):
    import imageio.v3 as iio

    try:
        data = iio.imread(path)
    except Exception as exc:  # imageio/pillow raise many types for corrupt files
        raise FormatError(f"not a readable PNG ({exc})", path) from None
    if data.ndim == 3:
        data = _grey_from_channels(data, path)
    return data, int(data.dtype.itemsize * 8)


def read_image_file(path) -> tuple[np.ndarray, int]:
    """Frames ``(n, rows, cols)`` (uint8/uint16, memmap when possible) and the file's bits."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        data, bits = _read_tiff(path)
    elif suffix == ".png":
        data, bits = _read_png(path)
    else:
        raise FormatError(
            f"unsupported image type {suffix!r}; FECO frames must be "
            f"{', '.join(IMAGE_SUFFIXES)} files",
            path,
        )
    if data.dtype not in (np.uint8, np.uint16):
        raise FormatError(
            f"{data.dtype} pixels; FECO frames must be 8- or 16-bit unsigned "
            "integers (the camera's raw counts)",
            path,
        )
    if data.ndim < 2 or min(data.shape[-2:]) < 2:
        raise FormatError(f"image of shape {data.shape} is not a 2-D frame", path)
    data = data.reshape((-1,) + data.shape[-2:])
    return data, bits


def collect_image_paths(paths) -> tuple[list[Path], bool]:
    """The image files, naturally sorted, and whether they came from a folder."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise FormatError("no FECO image files given")
    if len(paths) == 1 and paths[0].is_dir():
        folder = paths[0]
        files = [
            p
            for p in folder.iterdir()
            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
        ]
        if not files:
            raise FormatError(f"no {', '.join(IMAGE_SUFFIXES)} files in the folder", folder)
        kinds = {"png" if p.suffix.lower() == ".png" else "tiff" for p in files}
        if len(kinds) > 1:
            raise FormatError(
                "the folder holds both TIFF and PNG files; pass the files of the stack explicitly",
                folder,
            )
        return sorted(files, key=_natural_key), True
    for p in paths:
        if p.is_dir():
            raise FormatError(
                "a folder among several paths; give one folder or a list of image files", p
            )
        if not p.is_file():
            raise FormatError("file not found; check the path", p)
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            raise FormatError(
                f"unsupported image type {p.suffix!r}; FECO frames must be "
                f"{', '.join(IMAGE_SUFFIXES)} files",
                p,
            )
    return sorted(paths, key=_natural_key), False


def read_frames(files: list[Path]) -> tuple[np.ndarray, int]:
    first, bits = read_image_file(files[0])
    if len(files) == 1:
        return first, bits
    shape, dtype = first.shape[1:], first.dtype
    n0 = first.shape[0]
    out = np.empty((n0 * len(files),) + shape, dtype=dtype)
    out[:n0] = first
    pos = n0
    for path in files[1:]:
        data, b = read_image_file(path)
        if data.shape[1:] != shape or data.dtype != dtype:
            raise FormatError(
                f"frame of shape {data.shape[1:]} {data.dtype} differs from the first file's "
                f"{shape} {dtype} ({files[0].name}); all frames of a stack must have one shape "
                "and bit depth",
                path,
            )
        n = data.shape[0]
        if pos + n > out.shape[0]:
            out = np.concatenate([out[:pos], data])
        else:
            out[pos : pos + n] = data
        pos += n
        bits = max(bits, b)
    return out[:pos], bits
