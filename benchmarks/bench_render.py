"""Speed of the built-in renderer (`depth-wm convert synthetic`), and what its scenes let a probe see.

    python benchmarks/bench_render.py [--domains field field_dusk offroad] [--episodes 2] [--frames 100]
        [--size 64] [--repeats 3] [--stats]

Per domain: frames/s of `synthetic.render` (ray casting plus writing the raw robolog / TartanGround files),
best of `--repeats` runs, per wall-clock second and per CPU second of the process (on a shared machine the
wall-clock rate drops with the load; the CPU rate shows the renderer's own cost). With `--stats`, also the scene
statistics of `dataset_conversion/scene_stats.py` (within-episode variance share of every `delta_pose` and
action dimension, median image motion in 64-px pixels) and two ridge probes to `delta_pose` (PCA fit on the
training episodes, skill = 1 - MSE / MSE of the training mean on held-out episodes, per dimension): raw
pixels (frames t, t+1 and their difference, 16 x 16 gray) and local flow (Lucas-Kanade per 8 x 8 block),
which shows how much of the motion a model that computes image motion can read.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from dataset_conversion.sources import robolog, synthetic, tartanground
from dataset_conversion.sources.base import ReaderOptions

DIMS = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")


def render_fps(domain: str, episodes: int, frames: int, size: int, repeats: int) -> tuple[float, float]:
    """Best frames/s over `repeats` renderings: (per wall-clock second, per CPU second of this process)."""
    best_wall = best_cpu = 0.0
    for r in range(repeats):
        tmp = Path(tempfile.mkdtemp(prefix="bench_render_"))
        try:
            t, c = time.perf_counter(), time.process_time()
            synthetic.render(domain, tmp / "raw", episodes, frames, size, seed=r)
            best_wall = max(best_wall, episodes * frames / (time.perf_counter() - t))
            best_cpu = max(best_cpu, episodes * frames / (time.process_time() - c))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return best_wall, best_cpu


def _episode_pairs(domain: str, raw: Path):
    """Gray 64-px frames t and t+1, delta_pose and episode id of every pair the converter would write."""
    import cv2

    from dataset_conversion.convert import ConvertSettings, episode_segments

    reader = robolog if synthetic.READER_OF_DOMAIN[domain] == "robolog" else tartanground
    opts = ReaderOptions()
    settings = ConvertSettings(synthetic.READER_OF_DOMAIN[domain], "local/b", 64, 10, "fail", "poses", 0.5, opts)
    A, B, Y, E = [], [], [], []
    for e, spec in enumerate(reader.list_episodes(raw, opts)):
        ep = reader.open_episode(spec, opts)
        for plan in episode_segments(ep, settings)[0]:
            idx = [int(i) for i in plan["indices"]] + [int(plan["indices"][-1]) + 1]
            g = [cv2.resize(cv2.cvtColor(ep.read_rgb(i), cv2.COLOR_RGB2GRAY), (64, 64),
                            interpolation=cv2.INTER_AREA).astype(np.float64) / 255.0 for i in idx]
            A += g[:-1]
            B += g[1:]
            Y.append(plan["delta_pose"])
            E += [e] * (len(idx) - 1)
    return np.array(A), np.array(B), np.concatenate(Y).astype(np.float64), np.array(E)


def _downsample(x: np.ndarray, side: int) -> np.ndarray:
    n = x.shape[1] // side
    return x.reshape(len(x), side, n, side, n).mean((2, 4)).reshape(len(x), -1)


def pixel_features(a: np.ndarray, b: np.ndarray, side: int = 16) -> np.ndarray:
    """Raw pixels: [frame t, frame t+1, their difference], each averaged down to side x side."""
    a, b = _downsample(a, side), _downsample(b, side)
    return np.concatenate([a, b, b - a], 1)


def flow_features(a: np.ndarray, b: np.ndarray, cell: int = 8) -> np.ndarray:
    """Local image motion: per cell x cell block, the least-squares (Lucas-Kanade) flow of a -> b."""
    gu, gv = np.gradient((a + b) / 2, axis=2), np.gradient((a + b) / 2, axis=1)
    gt = b - a
    n = a.shape[1] // cell

    def block(x):
        return x.reshape(len(x), n, cell, n, cell).sum((2, 4))

    uu, vv, uv, ut, vt = block(gu * gu), block(gv * gv), block(gu * gv), block(gu * gt), block(gv * gt)
    det = uu * vv - uv * uv + 1e-6
    fu, fv = (-vv * ut + uv * vt) / det, (uv * ut - uu * vt) / det
    return np.concatenate([fu.reshape(len(a), -1), fv.reshape(len(a), -1)], 1)


def probe_skill(X: np.ndarray, Y: np.ndarray, E: np.ndarray, n_train: int, n_pca: int = 64) -> np.ndarray:
    """Ridge on the PCA (fit on the training episodes) of X -> Y; lambda by leave-one-episode-out CV on the
    training episodes; skill = 1 - MSE / MSE of the training mean, on the held-out episodes -> (D,)."""
    tr, te = E < n_train, E >= n_train
    mu, sd = X[tr].mean(0), X[tr].std(0) + 1e-6
    Z = (X - mu) / sd
    _, _, vt = np.linalg.svd(Z[tr], full_matrices=False)
    F = Z @ vt[:n_pca].T
    ym = Y[tr].mean(0)

    def fit(rows, lam):
        return np.linalg.solve(F[rows].T @ F[rows] + lam * np.eye(F.shape[1]), F[rows].T @ (Y[rows] - ym))

    cv = {lam: sum(((F[E == k] @ fit(tr & (E != k), lam) + ym - Y[E == k]) ** 2).sum() for k in range(n_train))
          for lam in (1e-1, 1e0, 1e1, 1e2, 1e3, 1e4)}
    W = fit(tr, min(cv, key=cv.get))
    return 1 - ((F[te] @ W + ym - Y[te]) ** 2).mean(0) / ((Y[te] - ym) ** 2).mean(0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domains", nargs="+", choices=synthetic.DOMAINS, default=list(synthetic.DOMAINS))
    p.add_argument("--episodes", type=int, default=2, help="episodes per timed rendering")
    p.add_argument("--frames", type=int, default=100, help="frames per episode")
    p.add_argument("--size", type=int, default=64, help="rendered image side")
    p.add_argument("--repeats", type=int, default=3, help="timed renderings per domain; the best is printed")
    p.add_argument("--stats", action="store_true", help="also print scene statistics and the raw-pixel probe "
                   "(renders 10 episodes x 100 frames per domain: 8 to fit, 2 held out)")
    args = p.parse_args()
    for domain in args.domains:
        wall, cpu = render_fps(domain, args.episodes, args.frames, args.size, args.repeats)
        print(f"{domain:11s} render {wall:7.1f} frames/s at {args.size} px, {cpu:7.1f} frames per CPU second "
              f"(best of {args.repeats})", flush=True)
    if not args.stats:
        return
    from dataset_conversion import scene_stats

    for domain in args.domains:
        tmp = Path(tempfile.mkdtemp(prefix="bench_render_stats_"))
        try:
            raw = synthetic.render(domain, tmp / "raw", 10, 100, 64, seed=0)
            st = scene_stats.log_statistics(synthetic.READER_OF_DOMAIN[domain], raw)
            dp_share, act_share = st.shares()
            a, b, y, e = _episode_pairs(domain, raw)
            pixel = probe_skill(pixel_features(a, b), y, e, n_train=8)
            flow = probe_skill(flow_features(a, b), y, e, n_train=8)
            print(f"{domain}: median image motion {np.median(st.motion_px):.2f} px/step at 64 px")
            print(f"  within-episode variance share, delta_pose {dict(zip(DIMS, dp_share.round(3)))}")
            print(f"  within-episode variance share, action (v_x v_y w_z) {act_share.round(3)}")
            print(f"  corr(dx, dz) {np.corrcoef(st.delta_pose[:, 0], st.delta_pose[:, 2])[0, 1]:.3f}, "
                  f"corr(droll, dyaw) {np.corrcoef(st.delta_pose[:, 3], st.delta_pose[:, 5])[0, 1]:.3f}")
            print(f"  probe skill on 2 held-out episodes, raw pixels {dict(zip(DIMS, pixel.round(3)))}")
            print(f"  probe skill on 2 held-out episodes, local flow {dict(zip(DIMS, flow.round(3)))}", flush=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
