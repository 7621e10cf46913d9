"""Conversion speed: frames/s of `convert` vs the bare cost of decoding its inputs and encoding its outputs.

    python benchmarks/bench_convert.py [--domain field] [--episodes 4] [--frames 60] [--size 64] [--workers N]

Renders a synthetic robolog (or TartanGround) log, then times
  decode  : reading every source RGB + depth file (the reader's own decoders),
  encode  : LeRobot's encoders alone (AV1 RGB + lossless 12-bit HEVC depth) on already-resized frames,
  convert : the full conversion (workers in parallel),
and prints frames/s and the ratios convert / (decode + encode). A ratio near 1 (or above, with several
workers) means the converter adds little on top of the unavoidable codec work.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from dataset_conversion import depth as D  # noqa: E402
from dataset_conversion import writer as W  # noqa: E402
from dataset_conversion.convert import convert  # noqa: E402
from dataset_conversion.sources import robolog, synthetic, tartanground  # noqa: E402
from dataset_conversion.sources.base import ReaderOptions  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--domain", choices=synthetic.DOMAINS, default="field")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--size", type=int, default=64, help="rendered and output image side")
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_convert_"))
    try:
        t = time.perf_counter()
        raw = synthetic.render(args.domain, tmp / "raw", args.episodes, args.frames, args.size, seed=0)
        t_render = time.perf_counter() - t
        reader = robolog if args.domain == "field" else tartanground
        opts = ReaderOptions()
        # decode: the inputs alone
        t = time.perf_counter()
        frames = []
        for spec in reader.list_episodes(raw, opts):
            ep = reader.open_episode(spec, opts)
            for i in range(len(ep.stamps_ns)):
                frames.append((D.crop_resize_rgb(ep.read_rgb(i), args.size),
                               D.crop_resize_depth(ep.read_depth(i), args.size)))
        t_decode = time.perf_counter() - t
        n = len(frames)
        # encode: LeRobot's writer on ready frames (one episode per source episode, like the converter)
        t = time.perf_counter()
        w = W.EpisodeWriter("local/bench", tmp / "encode_only", 10, args.size, None)
        zeros = {W.STATE_KEY: np.zeros(7, np.float32), W.ACTION_KEY: np.zeros(3, np.float32),
                 W.DELTA_POSE_KEY: np.zeros(6, np.float32)}
        with W.quiet_encoders():
            for k, (rgb, depth) in enumerate(frames):
                w.add_frame({W.RGB_KEY: rgb, W.DEPTH_KEY: depth[..., None], W.STAMP_KEY: np.array([k], np.int64),
                             "task": "bench", **{key: v.copy() for key, v in zeros.items()}})
                if (k + 1) % args.frames == 0:
                    w.save_episode()
            w.finalize()
        t_encode = time.perf_counter() - t
        # convert: everything
        t = time.perf_counter()
        summary = convert(synthetic.READER_OF_DOMAIN[args.domain], raw, "local/bench", tmp / "converted",
                          image_size=args.size, workers=args.workers, progress=False)
        t_convert = time.perf_counter() - t
        fps = lambda sec: n / sec  # noqa: E731
        print(f"{n} frames ({args.episodes} x {args.frames}, {args.size} px, {args.domain}); "
              f"{summary.frames} written, workers={args.workers or os.cpu_count()}")
        print(f"render   {fps(t_render):8.1f} frames/s")
        print(f"decode   {fps(t_decode):8.1f} frames/s")
        print(f"encode   {fps(t_encode):8.1f} frames/s")
        print(f"convert  {fps(t_convert):8.1f} frames/s")
        print(f"ratio convert / (decode + encode) speed: {(t_decode + t_encode) / t_convert:.2f}")
        print(f"ratio convert / encode speed:            {t_encode / t_convert:.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
