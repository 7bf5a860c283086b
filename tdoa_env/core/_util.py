"""Tiny array helpers for the hot path (numpy's general wrappers cost microseconds a call)."""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray


def is_real(x: object) -> bool:
    """A real scalar: a Python or numpy number, not a boolean (the scalar arguments' check)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def norm(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norm over the last axis (what ``np.linalg.norm(x, axis=-1)`` gives, cheaper)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def gather_rows(a: NDArray, index: NDArray[np.intp]) -> NDArray:
    """``a[b, index[b, j]]`` for a (B, M, ...) and index (B, k): rows of each batch element."""
    return a[np.arange(a.shape[0])[:, None], index]


def real_array(name: str, x: ArrayLike) -> NDArray[np.float64]:
    """``x`` as a float64 array; ``ValueError`` naming ``name`` for ragged, complex or non-numeric input."""
    try:
        arr = np.asarray(x)
    except ValueError as exc:  # ragged nested sequences
        raise ValueError(f"{name} must be a rectangular array of numbers: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


# det(G) below this fraction of (trace(G) / 3)^3 is treated as rank deficient: a condition
# number above ~1e12, where the 3x3 inverse has no correct digits left anyway. The degeneracy
# test of the geometry functions and of the ranking kernels (numba reads them at compile time).
DEGENERATE_RTOL = 1e-12
DEGENERATE_ATOL = 1e-14


# Largest std accepted, m: its square and the CRLB built on it stay far from float overflow.
MAX_SIGMA = 1e100


def std_array(name: str, x: ArrayLike, *, positive: bool = False) -> NDArray[np.float64]:
    """A standard deviation (scalar or array, m) as float64: real numbers (not booleans, strings,
    bytes, complex or objects), finite, ``>= 0`` (``> 0`` with ``positive``) and at most
    :data:`MAX_SIGMA`. The one checker of every std the core takes; ``ValueError`` naming
    ``name`` otherwise."""
    if isinstance(x, (bool, np.bool_)) or np.asarray(x).dtype.kind == "b":
        raise ValueError(f"{name} must hold real numbers (a std in m), got a boolean {x!r}")
    arr = real_array(name, x)
    low = "> 0" if positive else ">= 0"
    bad_low = (arr <= 0).any() if positive else (arr < 0).any()
    if not np.isfinite(arr).all() or bad_low or (arr > MAX_SIGMA).any():
        raise ValueError(f"{name} must be finite, {low} and <= {MAX_SIGMA:g} m")
    return arr
