"""The evaluation's small linear algebra with numpy's BLAS threads as loaded vs one thread (common/blas_threads.py).

The evaluation works on 192-d latents: eigh of a 192 x 192 covariance (PCA, spectra, subspace overlap) and
ridge solves (the VO probe). Each case runs `--reps` times with the BLAS thread count as loaded (OpenBLAS:
one per core) and with `single_blas_thread`'s limit of one; the ratio is as-loaded time / one-thread time.
Run it on an idle machine and again beside a training (`--busy` starts one CPU-bound process per core for
the measurement): OpenBLAS's threads spin waiting for each other when the cores are taken.

    python benchmarks/bench_blas_threads.py            # ~1 min on 2 cores
    python benchmarks/bench_blas_threads.py --busy
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from lerobot_depth_wm.common.precision import cpu_identity


def _spin(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def cases(rng: np.random.Generator) -> dict:
    z = rng.standard_normal((2000, 192))
    y = rng.standard_normal((2000, 3))

    def eigh():
        zc = z - z.mean(0)
        np.linalg.eigh(zc.T @ zc / (len(z) - 1))

    def ridge():
        np.linalg.solve(z.T @ z + 1.0 * np.eye(z.shape[1]), z.T @ y)

    return {"eigh 192x192 covariance": eigh, "ridge solve 2000x192": ridge}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=50, help="calls per case and thread setting (default 50)")
    parser.add_argument("--busy", action="store_true", help="keep every core busy with a spinning process meanwhile")
    args = parser.parse_args()
    blas = [f"{i['internal_api']} x{i['num_threads']}" for i in threadpool_info() if i["user_api"] == "blas"]
    print(f"CPU: {cpu_identity()[0]}, {os.cpu_count()} cores; BLAS as loaded: {', '.join(blas) or 'none found'}; "
          f"{'plus one spinning process per core' if args.busy else 'no load added'}")
    stop = mp.Event()
    hogs = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(os.cpu_count() if args.busy else 0)]
    for h in hogs:
        h.start()
    try:
        print("| case | as loaded (s) | one thread (s) | ratio |\n|---|---|---|---|")
        for name, fn in cases(np.random.default_rng(0)).items():
            fn()  # warm-up
            t = time.perf_counter()
            for _ in range(args.reps):
                fn()
            loaded = time.perf_counter() - t
            with threadpool_limits(limits=1, user_api="blas"):
                t = time.perf_counter()
                for _ in range(args.reps):
                    fn()
                one = time.perf_counter() - t
            print(f"| {name} x{args.reps} | {loaded:.2f} | {one:.2f} | {loaded / one:.1f} |")
    finally:
        stop.set()
        for h in hogs:
            h.join()


if __name__ == "__main__":
    main()
