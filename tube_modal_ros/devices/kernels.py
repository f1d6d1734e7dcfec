"""Compiled loops for what array operations express only at a large overhead.

The streaming plant's scan over chunk states (Z[m+1] = L Z[m] + V[m] for 30 modes and a few
hundred chunks per block) is a few thousand complex multiply-adds, but as numpy calls
(grouped products and a loop over groups) it costs as much time as the block's whole matrix
product. numba compiles it on first use and keeps the machine code on disk; where numba is
not installed, or ``TUBE_MODAL_KERNELS=numpy`` is set, the plant uses its numpy scan (the
same results to rounding).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

__all__ = ["chunk_scan"]

_cache: dict[str, Any] = {}


def _compile() -> Callable[..., Any] | None:
    if os.environ.get("TUBE_MODAL_KERNELS", "numba") == "numpy":
        return None
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(cache=True, nogil=True)  # type: ignore[misc]
    def scan(z0: Any, increments: Any, factor: Any, out: Any) -> Any:  # pragma: no cover
        count, n = increments.shape
        for m in range(n):
            out[0, m] = z0[m]
        for c in range(count):
            for m in range(n):
                out[c + 1, m] = factor[m] * out[c, m] + increments[c, m]
        return out

    return scan  # type: ignore[no-any-return]


def chunk_scan() -> Callable[..., Any] | None:
    """``scan(z0, increments, factor, out)``: out[0] = z0, out[c+1] = factor * out[c] +
    increments[c] (complex, modes along the last axis), compiled; or None without numba."""
    if "scan" not in _cache:
        _cache["scan"] = _compile()
    return _cache["scan"]  # type: ignore[no-any-return]
