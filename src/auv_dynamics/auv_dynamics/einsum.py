"""The step code's ``einsum``: numpy's own C routine, without its Python dispatch.

``np.einsum(..., optimize=False)`` (the default) does nothing but call
``numpy._core.multiarray.c_einsum`` with the same operands, so this is the same
computation, bit for bit.  Skipping the dispatch saves ~2.5 µs a call (numpy 2.4: 2.3
against 4.8 µs for one 4-vector on the EPYC of benchmarks/README.md); a step of the plant
and the autopilot makes ~9 calls, for one vehicle and for a Monte-Carlo batch alike.
einsum rather than ``@``: it sums a row the same way for one vehicle and for a batch, so
run i of a batch equals the single run bit for bit (BLAS's gemv and gemm do not).
If a numpy release drops the private name, this falls back to ``np.einsum``.
"""
from __future__ import annotations

import numpy as np

try:
    from numpy._core.multiarray import c_einsum as einsum
except ImportError:  # pragma: no cover - another numpy layout
    einsum = np.einsum

__all__ = ["einsum"]
