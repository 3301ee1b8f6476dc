"""One place that decides how the numeric kernels are compiled.

The control laws, observers, reference shaper and plant are written as plain
scalar Python functions over float64 state/parameter arrays (``math`` only, no
objects), so that the same source runs both interpreted and compiled by numba.
Compiled, one closed-loop step costs well under a microsecond; interpreted, the
paper's suite at 0.1 ms (millions of steps) would take minutes.

``njit`` compiles with an on-disk cache. numba invalidates a cached function only
when *its own* source file changes, not when a kernel it calls (in another module)
does, which silently runs a stale law. So the cache lives in a directory keyed on
a hash of every source file of this package: any edit gets a fresh cache.
Set ``PMSM_NO_JIT=1`` to run the kernels interpreted (debugging, coverage, or a
machine without numba); ``PMSM_NUMBA_CACHE`` overrides the cache root.
"""
import hashlib
import os
from pathlib import Path

try:  # numba is a declared dependency; the fallback keeps the core importable
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba = None

JIT_ENABLED = _numba is not None and os.environ.get('PMSM_NO_JIT', '0') != '1'


def _source_digest() -> str:
    package = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for path in sorted(package.rglob('*.py')):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> Path:
    root = os.environ.get('PMSM_NUMBA_CACHE')
    if root is None:
        base = os.environ.get('XDG_CACHE_HOME') or os.path.join(
            os.environ.get('HOME') or '/tmp', '.cache')
        root = os.path.join(base, 'pmsm_control', 'numba')
    return Path(root) / _source_digest()


if JIT_ENABLED:
    # Consulted by numba whenever a cache is created, i.e. at each njit below.
    _numba.config.CACHE_DIR = str(_cache_dir())


def njit(func):
    """Compile ``func`` with numba (cached, nopython) when available and enabled."""
    if not JIT_ENABLED:
        return func
    return _numba.njit(cache=True)(func)
