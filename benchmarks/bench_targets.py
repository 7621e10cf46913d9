"""The performance targets, measured side by side in one process: every variant of a comparison runs in
the same round, rounds repeat, and each figure is the best round (the least disturbed by other jobs on a
shared machine; the median is printed too).

  1. depth teacher   training samples/s of depth_reg (bf16 inference-mode teacher, `teacher_dtype=auto`)
                     and of depth_reg with the float32 teacher (the previous code path) vs vanilla
  2. training step   samples/s at 224 px, fp32 and bf16 autocast, vs the LeWM reference: measured in the
                     same rounds with the reference's encoder (transformers `ViTModel`, built as LeWM's
                     `vit_hf` builds it) in place of ours, and vs the figures recorded with the reference's
                     whole public code on this machine type (REFERENCE below)
  4. deployment      RGB-only encode + predict of one frame, batch 1: PyTorch eager fp32 / bf16, the
                     compiled bf16 / fp32 step (lerobot_depth_wm/deploy/compiled_step.py; ~2-4 min to compile on 2 cores),
                     the AOTInductor package of `depth-wm export --aoti` (auto precision; compiled once, its
                     load time printed), ONNX Runtime (the `depth-wm export --onnx` graph), each with its
                     difference to fp32; merged vs vanilla predictor
  5. planning        CEM latency, cem_samples x cem_iterations x cem_horizon of the config

    python benchmarks/bench_targets.py                  # CPU: 224 px batch 8 and 64 px batch 32 (~10 min)
    python benchmarks/bench_targets.py --device cuda    # GPU: 224 px bf16 batch 128, with MFU (~3 min)

The loader (target 3) has its own script: benchmarks/bench_loader.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from bench_train import CONFIGS, load_config, synthetic_batch, sync

from lerobot_depth_wm.common.precision import cpu_description, has_fast_bf16

from lerobot.optim import AdamWConfig

from lerobot_depth_wm import DepthLewmPolicy
from lerobot_depth_wm.deploy.aoti_export import load_frame_step, write_frame_step_package
from lerobot_depth_wm.deploy.compiled_step import compiled_frame_step, max_abs_diff
from lerobot_depth_wm.deploy.export import merge_policy
from lerobot_depth_wm.deploy.onnx_export import FrameStep, export_onnx
from lerobot_depth_wm.model.planner import cem_plan

# The LeWM reference's public code (HF ViT encoder, ARPredictor, SIGReg; 18.03M parameters), measured on
# this project's 2-core Intel Xeon (AMX), torch 2.11, 2 threads: training samples/s and one-frame latency.
REFERENCE = {
    ("depth_lewm_paper", "fp32"): 3.65, ("depth_lewm_paper", "bf16"): 4.58, ("depth_lewm_cpu", "fp32"): 17.9,
    "frame_ms_fp32": 36.5, "frame_ms_bf16": 113.0,
}
GPU_PEAK_BF16_TFLOPS = {"H100": 989.0, "H200": 989.0, "A100": 312.0}  # dense, from the vendors' data sheets


def rounds(fns: dict, n: int, device: str, gap: float = 0.0, block: int = 1) -> dict[str, tuple[float, float]]:
    """Run every fn `block` times in a row per round, `n` rounds (after one warm-up round); (best, median)
    seconds per call of each fn.

    `gap` seconds of idle before each timed call: how a camera at 10-20 Hz calls a frame step (OpenMP's
    threads have gone to sleep by then). It also keeps ONNX Runtime's worker threads, which spin for a while
    after a run returns, from being charged to whatever runs next in the round."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(n):
        for k, fn in fns.items():
            for _ in range(block):
                time.sleep(gap)
                sync(device)
                t0 = time.perf_counter()
                fn()
                sync(device)
                times[k].append(time.perf_counter() - t0)
    return {k: (min(v), statistics.median(v)) for k, v in times.items()}


class ReferenceViT(torch.nn.Module):
    """LeWM's encoder as its public code builds it: transformers `ViTModel` (no pooler, no mask token), CLS token
    of `last_hidden_state` (after the final LayerNorm), ImageNet normalisation in front as in its preprocessing.
    Sized like the config's ViT (ViT-Tiny for the paper: width 192, 12 layers, 3 heads, MLP 768): the same FLOPs
    and parameters as our ViTEncoder."""

    def __init__(self, cfg):
        super().__init__()
        from transformers import ViTConfig, ViTModel

        from lerobot_depth_wm.model.encoder import PixelNormalize

        config = ViTConfig(hidden_size=cfg.embed_dim, num_hidden_layers=cfg.encoder_depth,
                           num_attention_heads=cfg.encoder_heads, intermediate_size=cfg.encoder_mlp_dim,
                           image_size=cfg.image_size, patch_size=cfg.patch_size)
        self.vit = ViTModel(config, add_pooling_layer=False, use_mask_token=False)
        self.pixel_norm = PixelNormalize()
        self.image_size, self.out_dim = cfg.image_size, cfg.embed_dim

    def forward(self, images):
        out = self.vit(pixel_values=self.pixel_norm(images), interpolate_pos_encoding=True)
        return out.last_hidden_state[:, 0]


def train_step_fn(cfg, batch_size: int, device: str, bf16: bool, reference_encoder: bool = False,
                  foreach_adamw: bool = False):
    """One lerobot-train update: forward, backward, clip, the policy's optimizer preset (fused AdamW), or with
    `foreach_adamw` LeRobot's `adamw` (PyTorch's default multi-tensor AdamW) as the previous release built it."""
    policy = DepthLewmPolicy(cfg)
    if reference_encoder:
        policy.model.encoder = ReferenceViT(cfg)
    policy = policy.to(device).train()
    preset = cfg.get_optimizer_preset()
    if foreach_adamw:
        preset = AdamWConfig(lr=preset.lr, betas=preset.betas, eps=preset.eps, weight_decay=preset.weight_decay)
    opt = preset.build(policy.get_optim_params())
    batch = synthetic_batch(cfg, batch_size, device)

    def step():
        with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
            loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        opt.step()
        opt.zero_grad(set_to_none=True)

    return step


def step_flops(cfg, batch_size: int, device: str) -> float:
    """FLOPs of one training step (forward + backward, matmuls and attention), counted by PyTorch."""
    step = train_step_fn(cfg, batch_size, device, bf16=False)
    with FlopCounterMode(display=False) as counter:
        step()
    return float(counter.get_total_flops())


def bench_training(name: str, batch_size: int, device: str, precisions: list[str], n: int) -> None:
    base = load_config(name, device)
    variants = {
        "vanilla": dataclasses.replace(base, depth_weight=0.0, replinear_rank=0),
        "depth_reg": base,  # teacher_dtype=auto
        "depth_reg, fp32 teacher": dataclasses.replace(base, teacher_dtype="float32"),
    }
    print(f"\n[{name}] {base.image_size} px, patch {base.patch_size}, batch {batch_size}, {n} rounds")
    flops = {k: step_flops(variants[k], batch_size, device) for k in ("vanilla", "depth_reg")}
    print(f"  FLOPs per step: vanilla {flops['vanilla'] / 1e9:.1f} G, depth_reg {flops['depth_reg'] / 1e9:.1f} G: at equal "
          f"FLOP rates depth_reg / vanilla = {flops['vanilla'] / flops['depth_reg']:.2f}x; 0.90x needs the teacher's pass "
          f"to run {(flops['depth_reg'] / flops['vanilla'] - 1) / (1 / 0.9 - 1):.1f}x faster per FLOP than the student's step")
    reference = base.encoder_type == "vit"  # the reference's encoder (HF ViTModel) built to the same size
    for precision in precisions:
        fns = {k: train_step_fn(cfg, batch_size, device, precision == "bf16") for k, cfg in variants.items()}
        if reference:
            fns["vanilla, reference encoder"] = train_step_fn(variants["vanilla"], batch_size, device,
                                                              precision == "bf16", reference_encoder=True)
        fns["vanilla, foreach AdamW"] = train_step_fn(variants["vanilla"], batch_size, device, precision == "bf16",
                                                      foreach_adamw=True)
        res = rounds(fns, n, device)
        rate = {k: batch_size / best for k, (best, _) in res.items()}
        for k, (best, med) in res.items():
            print(f"  train {precision:4s} {k:26s} {rate[k]:8.2f} samples/s (median {batch_size / med:.2f})")
        print(
            f"  -> target 1 ({precision}): depth_reg / vanilla = {rate['depth_reg'] / rate['vanilla']:.2f}x "
            f"(fp32 teacher: {rate['depth_reg, fp32 teacher'] / rate['vanilla']:.2f}x; target >= 0.90x)"
        )
        print(f"  -> fused AdamW (the preset) / LeRobot's default foreach AdamW, vanilla: "
              f"{rate['vanilla'] / rate['vanilla, foreach AdamW']:.2f}x")
        if reference:
            side = rate["vanilla, reference encoder"]
            print(f"  -> target 2 ({precision}): vanilla / same model with the reference's encoder, same rounds = "
                  f"{rate['vanilla'] / side:.2f}x")
        ref = REFERENCE.get((name, precision)) if device == "cpu" else None
        if ref:
            print(f"  -> target 2 ({precision}): vanilla / LeWM reference recorded {ref} = {rate['vanilla'] / ref:.2f}x, "
                  f"depth_reg / reference = {rate['depth_reg'] / ref:.2f}x")
        if device.startswith("cuda") and precision == "bf16":
            peak = next((v for k, v in GPU_PEAK_BF16_TFLOPS.items() if k in torch.cuda.get_device_name()), None)
            achieved = flops["vanilla"] * rate["vanilla"] / batch_size / 1e12
            mfu = f"{achieved / peak:.1%} of {peak:.0f} TFLOP/s" if peak else "peak unknown for this GPU"
            print(f"  -> MFU (vanilla, bf16): {achieved:.1f} TFLOP/s = {mfu}")


@torch.no_grad()
def bench_deployment(name: str, device: str, n: int) -> None:
    """Every kept deployment path of the frame step, timed in the same rounds, with its max abs difference
    (latent, prediction) to float32 eager PyTorch on the same inputs."""
    cfg = load_config(name, device)
    policy = DepthLewmPolicy(cfg).eval()
    for pname, p in policy.named_parameters():  # trained-looking branches and gates (zero at init)
        if pname.endswith("branch_b") or "adaLN_modulation" in pname:
            p.normal_(std=0.02)
    merged = merge_policy(policy).to(device)
    vanilla = DepthLewmPolicy(dataclasses.replace(cfg, replinear_rank=0)).to(device).eval()
    x = [t.to(device) for t in FrameStep.example_inputs(cfg, 1)]
    reference = FrameStep(merged.model).eval()
    paths = {"pytorch fp32 eager": reference}
    if device == "cpu":
        paths["pytorch bf16 eager"] = compiled_frame_step(merged, "bf16", compile=False)
        for precision in ("bf16", "fp32"):
            step = compiled_frame_step(merged, precision)
            if step.compiled:
                paths[f"compiled {precision} (inductor)"] = step
                print(f"  compiled {precision} frame step (freezing, max_autotune): {step.compile_s:.0f} s to compile")
        with tempfile.TemporaryDirectory() as tmp:  # the loaded package keeps its own copy of the library
            meta = write_frame_step_package(merged, Path(tmp))  # what `depth-wm export --aoti` writes
            size = sum(f.stat().st_size for f in Path(tmp).iterdir()) / 2**20
            start = time.perf_counter()
            package = load_frame_step(tmp, policy=merged)  # includes its check against the fp32 policy
            load_s = time.perf_counter() - start
        if package.compiled:
            paths[f"aoti package {package.precision}"] = package
        print(f"  AOTInductor package ({meta['precision']}, max_autotune): {meta['compile_s']:.0f} s to build, "
              f"{size:.0f} MiB, {load_s:.2f} s to load and check in a process")
        try:
            import onnxruntime as ort
        except ImportError:
            print("  (onnxruntime not installed: pip install '.[onnx]' to measure the ONNX Runtime path)")
        else:
            with tempfile.TemporaryDirectory() as tmp:
                path = export_onnx(merged, Path(tmp) / "model.onnx")
                options = ort.SessionOptions()  # graph_optimization_level ORT_ENABLE_ALL is the default
                options.intra_op_num_threads = torch.get_num_threads()
                session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            feeds = dict(zip(("image", "past_latents", "action_blocks"), (t.numpy() for t in x), strict=True))
            paths["onnxruntime fp32"] = lambda *_: tuple(torch.from_numpy(a) for a in session.run(None, feeds))
    else:
        paths["pytorch bf16 autocast"] = lambda *a: _autocast(device, reference, a)
    expected = reference(*x)
    diff = {k: max_abs_diff(step(*x), expected) for k, step in paths.items()}
    calls = {k: (lambda step=step: step(*x)) for k, step in paths.items()}
    streaming = rounds(calls, n, device, block=5)  # frames back to back, 5 in a row per path and round
    idle = rounds(calls, n, device, gap=0.05)  # 50 ms idle before each frame
    print(f"\n[{name}] encode + predict one {cfg.image_size}-px frame, batch 1, {n} rounds "
          f"(OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')})")
    print(f"  {'':28s} {'back to back':>22s} {'50 ms idle before each':>26s}")
    for k in paths:
        (b, m), (bi, mi) = streaming[k], idle[k]
        print(f"  {k:28s} {b * 1e3:8.1f} ms (median {m * 1e3:5.1f}) {bi * 1e3:10.1f} ms (median {mi * 1e3:5.1f})  "
              f"max |diff| to fp32 eager {diff[k]:.1e}")
    if name == "depth_lewm_paper" and device == "cpu":
        best = min(streaming, key=lambda k: streaming[k][0])
        print(f"  -> target 4: best {streaming[best][0] * 1e3:.1f} ms back to back, {idle[best][0] * 1e3:.1f} ms after "
              f"50 ms idle, {best} (target <= 10 ms; LeWM reference {REFERENCE['frame_ms_fp32']} ms fp32)")
    m = merged.model
    z = m.projector(m.encoder(x[0])).view(1, -1)
    history = torch.cat([x[1], z[:, None]], dim=1)
    parts = rounds({"encoder + projector": lambda: m.projector(m.encoder(x[0])),
                    "condition + predictor": lambda: m.predictor(history, m.condition(x[2]))}, n, device, gap=0.05)
    print("  fp32 eager parts: " + ", ".join(f"{k} {b * 1e3:.1f} ms" for k, (b, _) in parts.items()))
    latents = torch.randn(16, cfg.history_size, cfg.embed_dim, device=device)
    blocks = torch.randn(16, cfg.history_size, cfg.frameskip * cfg.action_dim, device=device)
    pred = rounds({k: (lambda m=m: m.predict(latents, blocks)) for k, m in
                   (("unmerged", policy.to(device)), ("merged", merged), ("vanilla", vanilla))}, n * 3, device)
    print(f"  predictor batch 16: unmerged {pred['unmerged'][0] * 1e3:.2f} ms, merged {pred['merged'][0] * 1e3:.2f} ms, "
          f"vanilla {pred['vanilla'][0] * 1e3:.2f} ms; merged/vanilla = {pred['merged'][0] / pred['vanilla'][0]:.2f}x")


def _autocast(device, module, x):
    with torch.autocast(torch.device(device).type, dtype=torch.bfloat16):
        return module(*x)


@torch.no_grad()
def bench_planning(name: str, device: str, n: int) -> None:
    cfg = load_config(name, device)
    merged = merge_policy(DepthLewmPolicy(cfg).eval()).to(device)
    N, D, fA = cfg.history_size, cfg.embed_dim, cfg.frameskip * cfg.action_dim
    history, past, goal = (torch.randn(1, N, D, device=device), torch.randn(1, N - 1, fA, device=device),
                           torch.randn(1, D, device=device))

    def plan(bf16: bool):
        with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
            cem_plan(merged.model.predict, history, past, goal, horizon=cfg.cem_horizon, num_samples=cfg.cem_samples,
                     num_elites=cfg.cem_elites, num_iterations=cfg.cem_iterations, init_std=cfg.cem_init_std,
                     max_context=N)

    fns = {"fp32": lambda: plan(False)}
    if has_fast_bf16(device):
        fns["bf16 autocast"] = lambda: plan(True)
    res = rounds(fns, n, device)
    print(f"\n[{name}] CEM {cfg.cem_samples} samples x {cfg.cem_iterations} iterations x horizon {cfg.cem_horizon}, "
          f"batched over samples, {n} rounds")
    for k, (best, med) in res.items():
        print(f"  select_action plan {k:14s} {best:8.3f} s (median {med:.3f})")
    print(f"  -> target 5: {min(b for b, _ in res.values()):.3f} s (target <= 15 s on CPU, <= 0.1 s on GPU)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default: cpu)")
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds per comparison (default: 3 on CPU, 10 on GPU)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--only", nargs="+", choices=("train", "deploy", "plan"), default=["train", "deploy", "plan"],
                        help="which targets to measure (default: all)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    gpu = args.device.startswith("cuda")
    n = args.rounds or (10 if gpu else 3)
    torch.manual_seed(0)
    where = torch.cuda.get_device_name() if gpu else (
        f"{cpu_description()}, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    print(f"device={args.device} ({where}) threads={torch.get_num_threads()} torch {torch.__version__}")
    if "train" in args.only:
        if gpu:
            bench_training("depth_lewm_paper", 128, args.device, ["bf16"], n)
        else:
            # bf16 rows where the CPU has native bf16 (common/precision.py); emulated bf16 is several times slower
            precisions = ["fp32", "bf16"] if has_fast_bf16("cpu") else ["fp32"]
            if len(precisions) == 1:
                print("(no native bf16 on this CPU: bf16 training rows skipped; the policy trains in float32 here)")
            bench_training("depth_lewm_paper", 8, args.device, precisions, n)
            bench_training("depth_lewm_cpu", 32, args.device, precisions, n)
            # the CPU study's recipe at its own batch size, next to the same model on LeWM's encoder
            # (configs/depth_lewm_cpu_study.json, docs/results/recipe/)
            study_batch = json.loads((CONFIGS / "depth_lewm_cpu_study.json").read_text())["batch_size"]
            bench_training("depth_lewm_cpu_study", study_batch, args.device, precisions, n)
    if "deploy" in args.only:
        bench_deployment("depth_lewm_paper", args.device, n * 5)
    if "plan" in args.only:
        bench_planning("depth_lewm_paper", args.device, n)


if __name__ == "__main__":
    main()
