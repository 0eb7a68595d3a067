"""The step code's ``einsum``: numpy's public :func:`numpy.einsum`, in one place.

The plant and the autopilot compute every matrix-vector product and dot product of a
step with ``einsum`` rather than ``@``: einsum sums a row the same way for one vehicle
and for a batch, so run i of a Monte-Carlo batch equals the single run bit for bit
(BLAS's gemv and gemm do not, and neither does ``np.matvec`` for every memory layout).
``optimize`` stays at its default (False): a contraction of two operands has no better
path, and the path search would only add time.
"""

from __future__ import annotations

import numpy as np

einsum = np.einsum
"""``numpy.einsum`` itself (public API, no private numpy module)."""

__all__ = ["einsum"]
