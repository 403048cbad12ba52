"""The solver layer: one implicit step of each equation, on FiPy (`fvm`) or fast (`spectral`).

`equations.make_equation` builds an equation on either layer (both models build theirs
there); `backends` resolves ``solver.backend`` and ``solver.method`` for both models and says what
each costs in memory; `suite` fixes FiPy's solver suite before FiPy is first imported;
`reports` says how each linear solve ended; `kernels` are the numba kernels of the fast path.
Importing this package does not import FiPy.
"""

import os as _os

from particles._cache import key_caches_by_sources as _key_caches

# before any @njit(cache=True) of this folder is decorated (see `particles._cache`)
_key_caches(_os.path.dirname(_os.path.abspath(__file__)))
