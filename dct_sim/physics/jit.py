"""The one decorator of the compiled physics core.

The hot loops of the physics (the plant's sub-step loop with the synchroniser's contact logic,
the hydraulic chambers' Newton solves and force tables, the engine's cylinder pressure tables)
are plain Python functions compiled by numba. They are the only implementation: the monolith,
the nodes and the tests all call them, and with ``NUMBA_DISABLE_JIT=1`` the same source runs
as Python (slowly), which is how a debugger can step through it.

``cache=True`` keeps the machine code under ``__pycache__`` next to each module;
``./setup.sh`` compiles it once (``python -m dct_sim.physics.warm``), so no process pays the
compilation. ``fastmath`` stays off: the arithmetic is IEEE, in the written order, which keeps
the distributed run bit for bit equal to the monolith and both equal to the former Python.
"""
from __future__ import annotations

import numba

#: compile in nopython mode, cache on disk, release the GIL (a composed process runs several
#: nodes' physics while rclpy's executor threads wait)
kernel = numba.njit(cache=True, nogil=True, fastmath=False, error_model="python")
