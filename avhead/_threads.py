"""Run small-matrix linear algebra on one BLAS thread.

Batched LAPACK calls on many small matrices (Cholesky, eigendecompositions and solves of
81 × 81 covariances) gain nothing from BLAS threads, and on a busy machine OpenBLAS's thread
hand-offs make them 10-20 times slower. Large matrix products keep every thread.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

__all__ = ["blas_single_thread"]

_controller = None


@contextlib.contextmanager
def blas_single_thread() -> Iterator[None]:
    """Context in which BLAS/LAPACK use one thread (threadpoolctl)."""
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    with _controller.limit(limits=1, user_api="blas"):
        yield
