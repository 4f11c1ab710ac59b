"""The one switch between compiled and plain-Python hot code.

Every hot function in acrolearn is written once, as a plain Python function that
numba can compile, and decorated with :func:`njit` from here.  When numba is
installed and ``ACROLEARN_DISABLE_JIT`` (or numba's own ``NUMBA_DISABLE_JIT``) is not
set, the functions are compiled; otherwise they run as ordinary Python (the rig,
a Raspberry Pi without numba, runs them that way).  The undecorated function of a
compiled one is always available as ``func.py_func``; tests compare both paths.

Plain Python is about 100x slower than compiled code: it is for the rig, on purpose.  The
simulation commands of the CLI therefore refuse to start without numba (exit 2, naming
``acrolearn[fast]``; see :mod:`acrolearn._extras`) unless plain Python was asked for with
``ACROLEARN_DISABLE_JIT=1``.  :data:`NUMBA_ERROR` says why an installed numba did not
import (broken, e.g. built for another NumPy).
"""

from __future__ import annotations

import os

__all__ = ["njit", "NUMBA_AVAILABLE", "NUMBA_ERROR", "JIT_DISABLED", "JIT_ENABLED", "py_func"]

#: plain Python was asked for (ACROLEARN_DISABLE_JIT or NUMBA_DISABLE_JIT set, not "0")
JIT_DISABLED = os.environ.get("ACROLEARN_DISABLE_JIT", "0") not in ("", "0") or os.environ.get(
    "NUMBA_DISABLE_JIT", "0"
) not in ("", "0")

#: why numba, installed, fails to import (e.g. "ImportError: Numba needs NumPy 2.3 or less");
#: None when it imports or is not installed at all
NUMBA_ERROR: str | None = None
try:  # pragma: no cover - exercised by the environment, not by a branch test
    import numba as _numba

    NUMBA_AVAILABLE = True
except ImportError as e:  # pragma: no cover
    _numba = None
    NUMBA_AVAILABLE = False
    if not (isinstance(e, ModuleNotFoundError) and e.name == "numba"):
        NUMBA_ERROR = f"{type(e).__name__}: {e}"

JIT_ENABLED = NUMBA_AVAILABLE and not JIT_DISABLED


def njit(func=None, **kwargs):
    """Compile ``func`` with ``numba.njit(cache=True)`` when available, else return it.

    The plain function gets a ``py_func`` attribute pointing to itself so that callers
    can always reach the uncompiled path.
    """

    def wrap(f):
        if JIT_ENABLED:
            opts = {"cache": True, "nogil": True}
            opts.update(kwargs)
            return _numba.njit(**opts)(f)
        f.py_func = f
        return f

    if func is None:
        return wrap
    return wrap(func)


def py_func(f):
    """The plain-Python version of a hot function (itself when it is not compiled)."""
    return getattr(f, "py_func", f)
