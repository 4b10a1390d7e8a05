"""Reading instrument files into the data model, and the HDF5 results schema.

One module per file format, each ending in a
:class:`~ehd_pipeline.io.registry.FormatDescription` named ``FORMAT``; the
list in :mod:`ehd_pipeline.io.registry` registers them.
"""

from .registry import FormatDescription, find_format, formats, iter_curves, load
from .._lazy import lazy_exports

# the results file (h5py) is imported on first use
__getattr__, __dir__ = lazy_exports(
    __name__,
    globals(),
    {
        name: ".results"
        for name in ("AnalysisRecord", "ResultsFile", "read_results", "write_results")
    },
)

__all__ = [
    "FormatDescription",
    "find_format",
    "formats",
    "iter_curves",
    "load",
    "AnalysisRecord",
    "ResultsFile",
    "read_results",
    "write_results",
]
