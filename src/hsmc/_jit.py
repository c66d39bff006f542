"""Compilation settings shared by every compiled module of hsmc (numba).

1. ``JIT`` is for kernels called from other compiled code (inlined into their callers),
   ``LOOP`` for entry points called from Python.  Both cache to disk (``cache=True``),
   release the GIL (batches run on threads) and use IEEE division (x / 0 gives inf or
   nan, which the loop's divergence check catches).
2. numba keys each cached function on its own source file only: a cached caller is not
   recompiled when a callee in another file changes.  So the cache directory is keyed on
   a hash of *all* of hsmc's compiled sources (``COMPILED_MODULES``): any edit to any of
   them starts a fresh cache.  It lives under ``$NUMBA_CACHE_DIR`` (or the user's cache
   folder) in ``hsmc-<hash>``.  Import this module before defining compiled functions.
3. :func:`borrowed` is how compiled entry points take their arguments: numba counts a
   reference, atomically, each time an array is passed to an inlined kernel or taken out
   of a tuple, and in branchy kernels its optimiser cannot remove the pairs (measured:
   two inlined control laws per sample cost 90 ns instead of 12).  A borrowed array has
   no reference count, so these become no-ops.  Rule: an entry point borrows its
   arguments once, at its top; the caller (Python) owns every buffer for the duration of
   the call; compiled code never returns or keeps a borrowed array, and never borrows an
   array it allocated itself (numba may free it after its last use).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent

#: every source file of hsmc that defines compiled functions (relative to the package)
COMPILED_MODULES = (
    "_jit.py",
    "models/_twolink.py",
    "models/_chain.py",
    "models/_dynamics.py",
    "control/_laws.py",
    "control/_baselines.py",
    "control/_step.py",
    "sim/_loop.py",
    "sim/_nonideal.py",
    "sim/references.py",
    "study/_metrics.py",
    "deploy/_rt.py",
)


def _source_hash() -> str:
    h = hashlib.sha256()
    for rel in COMPILED_MODULES:
        f = _HERE / rel
        h.update(rel.encode())
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cache_root() -> Path:
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "numba"


def _configure_cache() -> None:
    target = _cache_root() / f"hsmc-{_source_hash()}"
    try:
        target.mkdir(parents=True, exist_ok=True)
        numba.config.CACHE_DIR = str(target)
    except OSError:  # unwritable: numba falls back to its own locations (or compiles in memory)
        pass


_configure_cache()

JIT = dict(cache=True, nogil=True, error_model="numpy", inline="always")
LOOP = dict(cache=True, nogil=True, error_model="numpy")

from numba import njit, types  # noqa: E402  (after the cache is configured)
from numba.core import cgutils  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


def _has_array(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    if isinstance(ty, types.BaseTuple):
        return any(_has_array(t) for t in ty.types)
    return False


def _borrow(context, builder, ty, val):
    if isinstance(ty, types.Array):
        ary = context.make_array(ty)(context, builder, value=val)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        ary.parent = cgutils.get_null_value(ary.parent.type)
        return ary._getvalue()
    if isinstance(ty, types.BaseTuple):
        out = val
        for i, sub in enumerate(ty.types):
            if _has_array(sub):
                out = builder.insert_value(out, _borrow(context, builder, sub, builder.extract_value(val, i)), i)
        return out
    return val


@intrinsic
def borrowed(typingctx, x):
    """``x`` (an array, or a tuple / namedtuple of arrays and scalars, nested) with every
    array's reference count detached: the same data, no reference counting (contract 3)."""

    def codegen(context, builder, signature, args):
        return _borrow(context, builder, signature.args[0], args[0])

    return x(x), codegen


@njit(**JIT)
def copy_into(src, dst):
    """dst[:] = src as an element loop: numba's slice assignment checks for overlap and may
    allocate a temporary, several times slower inside the loop."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(**JIT)
def fill(dst, value):
    """dst[:] = value as an element loop."""
    for i in range(dst.shape[0]):
        dst[i] = value
