"""Tiny array helpers for the hot path (numpy's general wrappers cost microseconds a call)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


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
