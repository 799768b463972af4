"""
Which OpenBLAS kernel this process runs, and a second one this CPU can run.

scripts/test runs the tests marked ``kernel`` (results that must not depend on the BLAS
kernel: bit-identical flights, bit-identical filtered and plain runs) a second time with
``OPENBLAS_CORETYPE`` set to :func:`other`, so a tolerance that only one kernel meets cannot
land. OpenBLAS picks its kernels at load time (DYNAMIC_ARCH builds, as numpy's and scipy's
wheels are); ``OPENBLAS_CORETYPE`` overrides the pick.

    python test/support/blas_kernel.py current     # e.g. Haswell
    python test/support/blas_kernel.py other       # e.g. SkylakeX (nothing: no second kernel)
"""

from __future__ import annotations

from pathlib import Path
import platform
import sys

import numpy  # noqa: F401 - loads the OpenBLAS whose kernel is asked for
import threadpoolctl

CANDIDATES = {
    # OPENBLAS_CORETYPE name: the CPU flags (/proc/cpuinfo) its kernels need
    'x86_64': (('SkylakeX', {'avx512f', 'avx512dq', 'avx512bw', 'avx512vl'}),
               ('Haswell', {'avx2', 'fma'}),
               ('Sandybridge', {'avx'}),
               ('Nehalem', {'sse4_2'})),
    'aarch64': (('NEOVERSEN1', {'asimd', 'atomics'}),
                ('ARMV8', {'asimd'})),
}


def current() -> str:
    """Return the kernel OpenBLAS runs in this process ('' if numpy has no OpenBLAS)."""
    for lib in threadpoolctl.threadpool_info():
        if lib.get('internal_api') == 'openblas':
            return str(lib.get('architecture') or '')
    return ''


def cpu_flags() -> set[str]:
    """Return the CPU's feature flags (empty where /proc/cpuinfo does not say)."""
    try:
        text = Path('/proc/cpuinfo').read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        key, _, value = line.partition(':')
        if key.strip() in ('flags', 'Features'):
            return set(value.split())
    return set()


def other() -> str:
    """Return a kernel other than :func:`current` that this CPU runs ('' if there is none)."""
    running = current().lower()
    if not running:
        return ''
    flags = cpu_flags()
    for name, needs in CANDIDATES.get(platform.machine(), ()):
        if name.lower() != running and needs <= flags:
            return name
    return ''


if __name__ == '__main__':
    print({'current': current, 'other': other}[sys.argv[1]]())
