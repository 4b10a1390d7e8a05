"""ehd_pipeline: elastohydrodynamic analysis of SFA and colloid-probe AFM measurements.

The public API is small:

* :func:`load` reads an instrument file into :class:`ForceCurve` or
  :class:`FilmProfiles` objects (SI units).
* :func:`read_results` reads a results file (HDF5, schema ``ehd-results/1``)
  into pandas DataFrames (parameters with errors, units, bounds and start
  values; analyses; measurements; point-wise arrays); :func:`load` of a
  results file returns its measurements.
* :func:`solve` runs the reference EHD solver on a :class:`Scene`.
* :class:`EhdError` is the base of every error the package raises.

See the README for the layout of the package and its conventions.
"""

from typing import TYPE_CHECKING

from ._lazy import lazy_exports
from .errors import EhdError, FormatError, MissingMetadataError

# The loaders, the solver and the data model pull in numpy, scipy and h5py; they
# are imported on first use so that ``import ehd_pipeline`` and ``ehd --help`` are fast.
__getattr__, __dir__ = lazy_exports(
    __name__,
    globals(),
    {
        "load": ".io",
        "read_results": "._read",
        "solve": ".solver",
        "Scene": ".solver",
        "ForceCurve": ".data",
        "FilmProfiles": ".data",
        "__version__": "._version",
        # the subpackages, as attributes of the package (``ehd_pipeline.io.formats()``)
        **{
            name: f".{name}"
            for name in (
                "data",
                "io",
                "solver",
                "physics",
                "analysis",
                "feco",
                "workflow",
                "report",
            )
        },
    },
)

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from ._version import __version__
    from .data import FilmProfiles, ForceCurve
    from ._read import read_results
    from .io import load
    from .solver import Scene, solve

__all__ = [
    "__version__",
    "load",
    "read_results",
    "solve",
    "Scene",
    "ForceCurve",
    "FilmProfiles",
    "EhdError",
    "FormatError",
    "MissingMetadataError",
]
