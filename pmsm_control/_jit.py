"""One place that decides how the numeric kernels are compiled.

The control laws, observers, reference shaper and plant are written as plain
scalar Python functions over float64 state/parameter arrays (``math`` only, no
objects), so that the same source runs both interpreted and compiled by numba.
Compiled, one closed-loop step costs well under a microsecond; interpreted, the
paper's suite at 0.1 ms (millions of steps) would take minutes.

``njit`` compiles with an on-disk cache. Set ``PMSM_NO_JIT=1`` to run the
kernels interpreted (debugging, coverage, or a machine without numba).
"""
import os

try:  # numba is a declared dependency; the fallback keeps the core importable
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba = None

JIT_ENABLED = _numba is not None and os.environ.get('PMSM_NO_JIT', '0') != '1'


def njit(func):
    """Compile ``func`` with numba (cached, nopython) when available and enabled."""
    if not JIT_ENABLED:
        return func
    return _numba.njit(cache=True)(func)
