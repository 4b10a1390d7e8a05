"""FECO interferometry: from raw spectrometer images to film-thickness profiles h(x, t).

The chain, one module a step (data flow one way)::

    images.load_feco_stack      TIFF / PNG frames + YAML sidecar  -> FecoStack
    calibration                 mercury lines or pixel/wavelength pairs -> WavelengthCalibration
    fringes.trace_fringes       peaks, sub-pixel, linked along the slit and in time -> FringeTrace
    optics                      Israelachvili's 3-layer equation, multilayer transfer matrix
    profiles.feco_profiles      -> FecoResult (FilmProfiles h(x, t) +- h_err, flags)
    figures                     one diagnostic figure per frame

Entry points: :func:`trace_stack` (a stack on disk -> :class:`FecoResult`: profiles,
trace, stack; nothing cached) and :func:`load_profiles` (-> ``[FilmProfiles]``), which
``ehd_pipeline.load(stack.tif)`` calls through the ``feco-stack`` format of
:mod:`ehd_pipeline.feco._format`. The pixels are read by :mod:`ehd_pipeline.io.feco_stack`
(io reads pixels, feco traces; io imports nothing from feco).
``ehd feco STACK... -o PROFILES.h5`` runs the chain from the command line; its
output loads with :func:`ehd_pipeline.load` as FilmProfiles and feeds ``ehd fit``.
"""

from .calibration import (
    MERCURY_LINES,
    WavelengthCalibration,
    calibrate_from_mercury,
    calibrate_from_pairs,
    load_calibration,
)
from .fringes import FringeTrace, Peaks, detect_peaks, trace_fringes
from .images import FecoStack, load_feco_stack, read_sidecar
from .optics import (
    MultilayerInterferometer,
    SymmetricInterferometer,
    israelachvili_thickness,
    small_separation_thickness,
)
from .dispersion import Cauchy, Tabulated
from .profiles import (
    FecoResult,
    feco_profiles,
    interferometer_from_config,
    load_profiles,
    trace_stack,
)

__all__ = [
    "MERCURY_LINES",
    "Cauchy",
    "Tabulated",
    "FecoResult",
    "FecoStack",
    "FringeTrace",
    "MultilayerInterferometer",
    "Peaks",
    "SymmetricInterferometer",
    "WavelengthCalibration",
    "calibrate_from_mercury",
    "calibrate_from_pairs",
    "detect_peaks",
    "feco_profiles",
    "interferometer_from_config",
    "israelachvili_thickness",
    "load_calibration",
    "load_feco_stack",
    "load_profiles",
    "read_sidecar",
    "small_separation_thickness",
    "trace_fringes",
    "trace_stack",
]
