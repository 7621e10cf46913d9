"""Training and inference speed of depth_lewm, printed as numbers and ratios measured in one run.

For the paper config (224 px) and the CPU config (64 px) it measures
  * training samples/s (forward + backward + AdamW step on a synthetic batch), fp32 and bf16 autocast,
  * per-frame encode + predict latency (eval mode, no grad),
  * predictor latency: unmerged (RepLinear branches) vs merged (export) vs vanilla (rank 0); merged and
    vanilla have the same architecture, so their ratio should be ~1.0 and unmerged slightly slower.

    python benchmarks/bench_train.py                 # CPU, ~2-3 minutes on 2 cores (224 px: batch 2, 1 timed step)
    python benchmarks/bench_train.py --device cuda   # GPU (bf16 autocast is what lerobot-train uses there)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch
from tqdm import tqdm

from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_depth_wm import DepthLewmConfig, DepthLewmPolicy
from lerobot_depth_wm.deploy.export import merge_policy
from lerobot_depth_wm.common.precision import cpu_description, has_fast_bf16  # the one rule for bf16

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def load_config(name: str, device: str, **overrides) -> DepthLewmConfig:
    path = CONFIGS / f"{name.removesuffix('.json')}.json"
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in CONFIGS.glob("*.json")))
        raise SystemExit(f"--configs {name}: no such file {path}. Pick from: {shipped}.")
    fields = dict(json.loads(path.read_text())["policy"])
    fields.pop("type")
    fields.update(device=device, dtype="float32", **overrides)
    S = fields["image_size"]
    fields["input_features"] = {
        "observation.images.rgb": PolicyFeature(FeatureType.VISUAL, (3, S, S)),
        "observation.images.depth": PolicyFeature(FeatureType.VISUAL, (1, S, S)),
    }
    fields["output_features"] = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
    return DepthLewmConfig(**fields)


def synthetic_batch(cfg: DepthLewmConfig, batch_size: int, device: str) -> dict[str, torch.Tensor]:
    T, S = cfg.history_size + 1, cfg.image_size
    return {
        cfg.rgb_key: torch.rand(batch_size, T, 3, S, S, device=device),
        cfg.depth_key: torch.rand(batch_size, T, 3, S, S, device=device),
        "action": torch.randn(batch_size, cfg.history_size * cfg.frameskip, 3, device=device),
    }


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def timed(fn, iters: int, warmup: int, device: str, desc: str) -> float:
    """Median seconds per call."""
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in tqdm(range(iters), desc=desc, leave=False):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def bench_training(cfg, batch_size, device, bf16, iters, warmup):
    policy = DepthLewmPolicy(cfg).to(device).train()
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=cfg.optimizer_lr)
    batch = synthetic_batch(cfg, batch_size, device)
    dev_type = torch.device(device).type

    def step():
        with torch.autocast(dev_type, dtype=torch.bfloat16, enabled=bf16):
            loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        opt.step()
        opt.zero_grad(set_to_none=True)

    sec = timed(step, iters, warmup, device, f"train {cfg.image_size}px {'bf16' if bf16 else 'fp32'}")
    return batch_size / sec


@torch.no_grad()
def bench_inference(cfg, batch_size, device, iters, warmup):
    """Per-frame encode+predict latency, and unmerged / merged / vanilla predictor latency."""
    policy = DepthLewmPolicy(cfg).to(device).eval()
    for name, p in policy.named_parameters():  # trained-looking branches and gates (zero at init)
        if name.endswith("branch_b") or "adaLN_modulation" in name:
            p.normal_(std=0.02)
    merged = merge_policy(policy).to(device)
    vanilla = DepthLewmPolicy(dataclasses.replace(cfg, replinear_rank=0)).to(device).eval()
    N, D = cfg.history_size, cfg.embed_dim
    frames = torch.rand(batch_size, N + 1, 3, cfg.image_size, cfg.image_size, device=device)
    blocks = torch.randn(batch_size, N, cfg.frameskip * 3, device=device)
    enc_pred = timed(lambda: policy.predict(policy.encode(frames)[:, :N], blocks), iters, warmup, device, "encode+predict")
    latents = torch.randn(batch_size, N, D, device=device)
    pred = {}
    for name, model in (("unmerged", policy), ("merged", merged), ("vanilla", vanilla)):
        pred[name] = timed(lambda m=model: m.predict(latents, blocks), iters * 3, warmup, device, f"predictor {name}")
    return enc_pred / (batch_size * (N + 1)), pred


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default: cpu)")
    parser.add_argument("--batch-size", type=int, default=None,
                        help="training batch (default: 128 on GPU; on CPU 2 at >= 128 px, 8 below)")
    parser.add_argument("--iters", type=int, default=None,
                        help="timed iterations after warm-up (default: 20 on GPU; on CPU 1 at >= 128 px, 3 below)")
    parser.add_argument("--configs", nargs="+", default=["depth_lewm_paper", "depth_lewm_cpu"],
                        help="configs/*.json to measure, by name with or without .json "
                             "(default: depth_lewm_paper depth_lewm_cpu)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: torch's choice). On a shared machine use 1: a busy core "
                             "stalls every multi-threaded op and inflates small-op latencies ~30x")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    gpu = args.device.startswith("cuda")
    warmup = 3 if gpu else 1
    torch.manual_seed(0)
    where = torch.cuda.get_device_name() if gpu else \
        f"{cpu_description()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}"
    print(f"device={args.device} ({where}) threads={torch.get_num_threads()}")
    for name in args.configs:
        cfg = load_config(name, args.device)
        large = cfg.image_size >= 128  # a 224-px step takes seconds on 2 CPU cores: keep it short
        batch_size = args.batch_size or (128 if gpu else 2 if large else 8)
        iters = args.iters or (20 if gpu else 1 if large else 3)
        fp32 = bench_training(cfg, batch_size, args.device, bf16=False, iters=iters, warmup=warmup)
        bf16 = bench_training(cfg, batch_size, args.device, bf16=True, iters=iters, warmup=warmup)
        per_frame, pred = bench_inference(cfg, min(batch_size, 16), args.device, iters, warmup)
        print(
            f"\n[{Path(name).stem}] image {cfg.image_size}px, history {cfg.history_size}, replinear_rank {cfg.replinear_rank}, "
            f"batch {batch_size}, {iters} timed iteration(s)"
        )
        print(f"  train samples/s   fp32 {fp32:8.2f}   bf16-autocast {bf16:8.2f}   bf16/fp32 = {bf16 / fp32:.2f}x")
        print(f"  encode+predict    {per_frame * 1e3:8.3f} ms per frame")
        print(
            f"  predictor latency unmerged {pred['unmerged'] * 1e3:.3f} ms, merged {pred['merged'] * 1e3:.3f} ms, "
            f"vanilla {pred['vanilla'] * 1e3:.3f} ms"
        )
        print(
            f"  ratios            unmerged/merged = {pred['unmerged'] / pred['merged']:.2f}x, "
            f"merged/vanilla = {pred['merged'] / pred['vanilla']:.2f}x"
        )


if __name__ == "__main__":
    main()
