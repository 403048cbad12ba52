"""The noise layer: the demographic noise's exact (Dornic) step.

`stream` draws from a numpy Generator (one stream per run); `keyed` draws every cell's numbers
from a counter-based generator keyed by (seed, step, lab-frame cell id), so that a result does
not depend on how the grid is split or windowed; `kernels` are their numba kernels. The public
functions of `stream` are re-exported here (``pdebact.noise.dornic``).
"""

import os as _os

from particles._cache import key_caches_by_sources as _key_caches

# before any @njit(cache=True) of this folder is decorated (see `particles._cache`)
_key_caches(_os.path.dirname(_os.path.abspath(__file__)))

from .stream import as_generator, demographic_step, dornic, noise_sigma  # noqa: E402

__all__ = ["as_generator", "demographic_step", "dornic", "noise_sigma"]
