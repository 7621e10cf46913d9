"""One BLAS thread for numpy's small linear algebra (the evaluation's probes, PCA and spectra).

The evaluation solves ridge probes, eigendecompositions and logistic regressions on 192-d latents: matrices
far too small for OpenBLAS's worker threads to help, and when the cores are busy (a training beside it, a
test run) those threads spin waiting for each other. benchmarks/bench_blas_threads.py measures it; on the
2-core Intel Xeon with both cores busy training, 50 eigh of a 192 x 192 covariance took 7.7 s with OpenBLAS's
2 threads and 1.4 s with one (ridge solves: 7.8 s and 2.2 s). torch's own threads (the encoders) are untouched.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

from threadpoolctl import threadpool_limits

F = TypeVar("F", bound=Callable)


def single_blas_thread(fn: F) -> F:
    """Run `fn` with numpy's BLAS (OpenBLAS, MKL, BLIS: whatever is loaded) limited to one thread, restored after."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
