"""``ehd_pipeline.read_results``: a results file as pandas DataFrames.

The function is :func:`ehd_pipeline.io.results.read_tables` (see there); this module
only gives it its public name without importing h5py and pandas with the package.
"""

from .io.results import read_tables as read_results

__all__ = ["read_results"]
