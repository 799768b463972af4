"""The planner's one-thread Cholesky switch: one thread inside, the old count after."""

import os

import numpy as np
import pytest
from scipy.linalg import lapack
from team_control.numerics.core.blas_threads import SingleThreaded
import threadpoolctl   # in requirements.txt: the switch must be tested, not skipped


def thread_counts(api: str | None = 'openblas') -> dict[str, int]:
    """Return the thread count of every loaded OpenBLAS (every thread pool: ``api=None``)."""
    return {lib.filepath: lib.num_threads
            for lib in threadpoolctl.ThreadpoolController().lib_controllers
            if api is None or lib.internal_api == api}


@pytest.fixture
def two_threads():
    """Run the test with every BLAS on two threads (so that the switch has work to do)."""
    with threadpoolctl.threadpool_limits(limits=2, user_api='blas'):
        blas = thread_counts()
        assert blas and all(count == 2 for count in blas.values()), blas
        yield thread_counts(api=None)


def test_single_threaded_switches_and_restores(two_threads):
    """Inside the block every OpenBLAS has one thread; after it, what it had before."""
    switch = SingleThreaded()
    a = np.asfortranarray(np.eye(50) * 4.0 + 0.1)
    with switch:
        assert set(thread_counts().values()) == {1}
        chol, info = lapack.dpotrf(a, lower=1)
    assert info == 0 and np.allclose(np.tril(chol) @ np.tril(chol).T, a)
    assert thread_counts(api=None) == two_threads


def test_single_threaded_restores_after_an_error(two_threads):
    """An exception inside the block (e.g. an ill-posed step) still restores the threads."""
    with pytest.raises(ZeroDivisionError):
        with SingleThreaded():
            1 / 0
    assert thread_counts(api=None) == two_threads


@pytest.mark.kernel
def test_openblas_runs_the_kernel_it_is_told():
    """
    With OPENBLAS_CORETYPE set, OpenBLAS runs that kernel (scripts/test's second run).

    What makes the ``kernel`` tests' second run under another kernel a real one: numpy's
    OpenBLAS reports the kernel it picked at load time (threadpoolctl).
    """
    from support import blas_kernel

    told = os.environ.get('OPENBLAS_CORETYPE')
    running = blas_kernel.current()
    print(f'OPENBLAS_CORETYPE={told}: OpenBLAS runs {running}')
    assert running, 'numpy has no OpenBLAS'
    if told:
        assert running.lower() == told.lower()
    other = blas_kernel.other()
    assert other.lower() != running.lower()
