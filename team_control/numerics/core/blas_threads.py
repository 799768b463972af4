"""
Run one LAPACK call single-threaded inside a multi-threaded BLAS recursion.

And a whole process's work on one thread (:class:`OneThreadEach`).

At the planner's sizes OpenBLAS's dpotrf is faster on one thread, while dtrtri, dtrmm
and dsyrk are faster on two (the figures: bench/README.md, "One BLAS thread for the
Cholesky"). :class:`SingleThreaded` switches every loaded OpenBLAS to one thread for
the Cholesky factorisation of each step and back afterwards, through threadpoolctl.
Without threadpoolctl, or with one thread already, it does nothing: the results are the
same either way, only the time differs.
"""

from __future__ import annotations

from types import TracebackType
from typing import Any


class SingleThreaded:
    """Context manager: OpenBLAS on one thread inside the ``with`` block."""

    def __init__(self) -> None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            self._libs: list[tuple[Any, int]] = []  # threadpoolctl is untyped
            return
        self._libs = [(lib, lib.num_threads) for lib in ThreadpoolController().lib_controllers
                      if lib.internal_api == 'openblas' and lib.num_threads > 1]

    def __enter__(self) -> None:
        for lib, _ in self._libs:
            lib.set_num_threads(1)

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        for lib, threads in self._libs:
            lib.set_num_threads(threads)


class OneThreadEach:
    """
    Context manager: every BLAS and OpenMP pool loaded so far on one thread in the block.

    For a process that shares the machine with others of its kind (a sweep's Dask
    workers: N workers, N cores). The pools are those threadpoolctl finds *now*: load
    numpy and scipy.linalg first. Without threadpoolctl it does nothing. ``threads``
    (after ``__enter__``): each pool's thread count inside the block, to say so.
    """

    def __init__(self) -> None:
        self._limit: Any = None  # threadpoolctl is untyped
        self.threads: dict[str, int] = {}

    def __enter__(self) -> OneThreadEach:
        try:
            from threadpoolctl import threadpool_info, threadpool_limits
        except ImportError:
            return self
        self._limit = threadpool_limits(limits=1)
        self.threads = {f"{info['internal_api']} {info['filepath'].rsplit('/', 1)[-1]}":
                        int(info['num_threads']) for info in threadpool_info()}
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if self._limit is not None:
            self._limit.restore_original_limits()
            self._limit = None
