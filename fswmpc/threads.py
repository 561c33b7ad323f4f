"""One BLAS thread per process: fswmpc's matrices are small (tens of states).

BLAS threads only contend for the cores with the simulation, the solver and the other
workers of a sweep, badly so on a loaded machine: a 4x4 matrix exponential took 9 ms
instead of 15 us with the cores busy, and two sweep workers with two BLAS threads each
ran 1.5 times slower on two cores. The command line, every sweep worker and the tests
call :func:`one_blas_thread` first; a program that imports fswmpc as a library decides
for itself.
"""

from __future__ import annotations


def one_blas_thread() -> None:
    # threadpoolctl limits only the BLAS libraries already loaded, and scipy ships its own OpenBLAS
    # beside numpy's: without loading it here, a first scipy.linalg import after this call kept two
    # threads, and every 3x3 expm of a plant's discretisation took 2-12 ms instead of 10 us.
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
