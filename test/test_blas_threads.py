"""The planner's one-thread Cholesky switch: one thread inside, the old count after."""

import numpy as np
import pytest
from scipy.linalg import lapack
from team_control.numerics.blas_threads import SingleThreaded
import threadpoolctl   # in requirements.txt: the switch must be tested, not skipped


def test_single_threaded_switches_and_restores():
    """Inside the block every OpenBLAS has one thread; after it, what it had before."""
    before = {lib.filepath: lib.num_threads
              for lib in threadpoolctl.ThreadpoolController().lib_controllers}
    switch = SingleThreaded()
    a = np.asfortranarray(np.eye(50) * 4.0 + 0.1)
    with switch:
        inside = threadpoolctl.ThreadpoolController().lib_controllers
        assert all(lib.num_threads == 1 for lib in inside if lib.internal_api == 'openblas')
        chol, info = lapack.dpotrf(a, lower=1)
    assert info == 0 and np.allclose(np.tril(chol) @ np.tril(chol).T, a)
    after = {lib.filepath: lib.num_threads
             for lib in threadpoolctl.ThreadpoolController().lib_controllers}
    assert after == before


def test_single_threaded_restores_after_an_error():
    """An exception inside the block (e.g. an ill-posed step) still restores the threads."""
    before = [lib.num_threads for lib in threadpoolctl.ThreadpoolController().lib_controllers]
    with pytest.raises(ZeroDivisionError):
        with SingleThreaded():
            1 / 0
    assert [lib.num_threads
            for lib in threadpoolctl.ThreadpoolController().lib_controllers] == before
