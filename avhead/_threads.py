"""Run small-matrix linear algebra on one BLAS thread.

Batched LAPACK calls on many small matrices (Cholesky, eigendecompositions and solves of
81 × 81 covariances) gain nothing from BLAS threads, and on a busy machine OpenBLAS's thread
hand-offs make them 10-20 times slower. Inference on one utterance is also faster on one
thread (and leaves the other cores to the caller); training's large matrix products keep
every thread.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import TypeVar

F = TypeVar("F", bound=Callable)

__all__ = ["blas_single_thread", "single_threaded"]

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


def single_threaded(func: F) -> F:
    """Decorator: run ``func`` inside :func:`blas_single_thread`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with blas_single_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
