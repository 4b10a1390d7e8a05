"""The reference EHD solver: sphere on a spring, Reynolds lubrication, deformable wall.

``solve(scene) -> SolveResult`` (:mod:`.core`); the scene contract is in
:mod:`.scene`; the numerical method in :mod:`.grid`, :mod:`.lubrication`,
:mod:`.system`, :mod:`.stepping`; the elastic kernels in :mod:`.kernels`; the compiled
(numba) kernels and integrator loop in :mod:`._kernels_nb` and :mod:`._loop_nb`.
"""

from .._lazy import lazy_exports

# scipy is imported on first use; the scene contract (.scene) stays importable cheaply
__getattr__, __dir__ = lazy_exports(
    __name__,
    globals(),
    {
        "solve": ".core",
        "influence_cache_info": ".core",
        "SolveResult": ".result",
        "Scene": ".scene",
        "load_scene": ".scene",
    },
)

__all__ = ["solve", "Scene", "SolveResult", "load_scene", "influence_cache_info"]
