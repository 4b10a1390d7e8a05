"""The ``feco-stack`` file format: how ``ehd_pipeline.load(stack.tif)`` reaches the tracing.

Registered by :data:`ehd_pipeline.io.registry.FORMAT_MODULES` (which lists this module by
its full name): the pixels are read by :mod:`ehd_pipeline.io.feco_stack`, the fringes
traced by :func:`ehd_pipeline.feco.load_profiles`. The suffixes ``.tif``/``.tiff`` are
this format's alone, so a TIFF without a sidecar (e.g. a mercury calibration exposure)
fails with an error that says where the sidecar was looked for; content sniffing
(unknown suffixes) claims a file only with the TIFF signature and a findable sidecar.
"""

from __future__ import annotations

from ..io.feco_stack import detect_feco
from ..io.registry import FormatDescription


def _load(path, **overrides):
    from .profiles import load_profiles

    return load_profiles(path, **overrides)


FORMAT = FormatDescription(
    name="feco-stack",
    label="FECO spectrometer image stack (TIFF + .feco.yaml sidecar), traced to film profiles",
    suffixes=(".tif", ".tiff"),
    detect=detect_feco,
    loader=_load,
    kind="sfa",
)
