"""The one decorator of the compiled physics core.

The hot loops of the physics (the plant's sub-step loop with the synchroniser's contact logic,
the hydraulic chambers' Newton solves and force tables, the engine's cylinder pressure tables)
are plain Python functions compiled by numba. They are the only implementation: the monolith,
the nodes and the tests all call them. Two ways to machine code, from the same source:

* ahead of time: ``./setup.sh`` compiles every kernel that Python calls, at the types its
  declared signature gives (``@kernel("f8(f8, f8)")``), into one extension module,
  ``dct_sim/physics/_compiled`` (``python -m dct_sim.physics.aot``). A process that calls
  them imports that module: no numba, no LLVM, no compilation (numba's own import alone is
  ~0.4 s of CPU, loading its cached kernels as much again: six node processes on two cores
  would spend at start-up what the compiled core gains in the run);
* just in time, when that module is missing or older than the sources (its digest of them
  differs: an edited kernel never runs stale machine code): numba compiles at the first call,
  cached on disk (``cache=True``, under ``__pycache__``).

``fastmath`` stays off either way: IEEE arithmetic in the written order, which keeps the
distributed run bit for bit equal to the monolith and both equal to the former pure-Python
physics (test/test_compiled_core.py). ``NUMBA_DISABLE_JIT=1`` with ``DCT_SIM_KERNELS=jit``
runs the same source as plain Python, for a debugger.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

JIT_OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="python")
#: the sources of the kernels (their digest names the ahead-of-time module's build)
KERNEL_MODULES = ("jit", "engine", "hydraulics", "plant_core", "synchroniser", "vehicle")
AOT_MODULE = "_compiled"
HERE = Path(__file__).resolve().parent

KERNELS: list["Kernel"] = []     # every kernel, in definition order
_numba = None
_aot: dict = {}                  # "module": the ahead-of-time module, or None


def _load_numba():
    """Import numba once, and teach it that a Kernel stands for its compiled dispatcher (so a
    kernel can call another kernel, of this module or another, by its name)."""
    global _numba
    if _numba is None:
        import numba
        from numba.extending import typeof_impl

        @typeof_impl.register(Kernel)
        def _typeof_kernel(val, c):
            return typeof_impl(val.dispatcher, c)
        _numba = numba
    return _numba


def sources_digest() -> str:
    """sha256 of the kernels' source files and the numba version they are compiled with."""
    from importlib.metadata import version
    h = hashlib.sha256(version("numba").encode())
    for name in KERNEL_MODULES:
        h.update((HERE / f"{name}.py").read_bytes())
    return h.hexdigest()


def digest_path() -> Path:
    return HERE / f"{AOT_MODULE}.digest"


def aot_module():
    """The ahead-of-time module if it is built from the current sources, else None."""
    if "module" not in _aot:
        _aot["module"] = None
        if os.environ.get("DCT_SIM_KERNELS", "") != "jit":
            try:
                built = digest_path().read_text().strip()
                if built == sources_digest():
                    import importlib
                    _aot["module"] = importlib.import_module(f"{__package__}.{AOT_MODULE}")
            except (OSError, ImportError):
                pass
    return _aot["module"]


class Kernel:
    """A physics kernel: the Python function, run as the ahead-of-time module's machine code
    when there is one for it, else compiled with numba at its first call."""

    def __init__(self, py_func, signature: str | None = None):
        self.py_func = py_func
        self.signature = signature          # the types Python calls it with (None: internal)
        self._dispatcher = None
        self._call = self._first_call
        self.compiled_by: str | None = None   # "aot" or "jit" once called from Python
        functools.update_wrapper(self, py_func)
        KERNELS.append(self)

    @property
    def export_name(self) -> str:
        """Its name in the ahead-of-time module: <module>__<function>."""
        return f"{self.py_func.__module__.rsplit('.', 1)[-1]}__{self.py_func.__name__}"

    @property
    def dispatcher(self):
        """numba's dispatcher of this kernel (compiles, or loads numba's cache, on first use)."""
        if self._dispatcher is None:
            self._dispatcher = _load_numba().njit(**JIT_OPTIONS)(self.py_func)
        return self._dispatcher

    def _first_call(self, *args):
        module = aot_module() if self.signature else None
        compiled = getattr(module, self.export_name, None) if module is not None else None
        self._call, self.compiled_by = (compiled, "aot") if compiled is not None else \
            (self.dispatcher, "jit")
        return self._call(*args)

    def __call__(self, *args):
        return self._call(*args)


def kernel(arg=None):
    """``@kernel`` or ``@kernel("signature")``: mark a function as a compiled kernel (nopython
    mode, the GIL released while it runs). The signature (numba's notation) is the one Python
    calls it with; it makes the kernel part of the ahead-of-time module."""
    if callable(arg):
        return Kernel(arg)
    return lambda f: Kernel(f, arg)
