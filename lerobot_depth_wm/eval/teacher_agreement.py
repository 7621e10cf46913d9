"""Teacher agreement: what the depth teacher's latent holds, and how close training brings the RGB latent to it.

The depth regularizer pulls each RGB latent toward sg[f(depth view)] with weight 0.1 (1 - cos). Whether it can
shape the RGB latent depends on two things this metric measures on held-out frames of a model and a dataset
with the depth map:

  cos            mean cos(z_rgb, z_teacher) over frames: 1 - the training's depth_loss, on unseen frames;
  cos_shuffled   the same with each teacher latent taken from a random other frame of the dataset: the cos of
                 no frame-level alignment (what is left is the shared mean direction);
  rank, share    effective rank and between-episode share of each latent (eval/spread.py);
  vo_skill       held-out VO skill (gap k) of the frozen-feature probe on each latent (eval/vo_probe.py, the
                 suite's splits and `probe_train`): does the teacher's latent carry the ego-motion the RGB
                 one lacks;
  view_std       per-pixel std over frames of the teacher view and of the RGB luma (in [0, 1] units): how much
                 the teacher's input changes from frame to frame (a depth map clipped at 1 m in front of a
                 ground robot changes little).

Both latents are computed as the loss computes them: every frame through the SAME encoder + projector, the
teacher view made by the policy's own preprocessor rule (processor_depth_lewm.depth_to_grayscale with the
model's cutoff, unit and polarity), and each view's BatchNorm on its own statistics, as training normalises
the RGB batch and the teacher batch separately. The statistics are those of a whole dataset (the large-batch
limit of training's 512-frame batches; random batches would give each frame a batch-dependent shift that the
VO probe, comparing frames t and t + k, would read as signal), of the models' training data, so that held-out
frames are encoded as the trained model's batches were. For RGB they are close to BatchNorm's running
statistics, which the suite's VO rows use (inference).
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_depth_wm.eval import spread
from lerobot_depth_wm.eval.data import EvalDataError, EvalDataset
from lerobot_depth_wm.model.teacher_view import LUMA_WEIGHTS
from lerobot_depth_wm.processor_depth_lewm import depth_to_grayscale

ENCODER_CHUNK = 256  # frames per encoder call (memory only: the encoder treats frames one by one)


def read_views(data: EvalDataset, config, depth_key: str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Every frame of `data`, in dataset order: (RGB (n, 3, H, W), teacher view (n, 3, H, W)), float in [0, 1].

    The depth map is read through LeRobot (float32 (1, H, W) in millimetres) and rendered with the policy's
    preprocessor rule for `config` (cutoff, unit, polarity).
    """
    key = depth_key or config.depth_key
    ds = data.dataset
    if key not in ds.meta.features:
        raise EvalDataError(f"Dataset {data.name!r} has no {key!r} feature (it has {sorted(ds.meta.features)}): "
                            "teacher agreement needs the depth map the teacher was trained on.")
    rgb, depth = [], []
    for row in range(data.n_frames):
        item = ds[row]
        rgb.append(item[data.image_key])
        depth.append(item[key])
    teacher = depth_to_grayscale(torch.stack(depth), config.depth_cutoff_m, config.depth_unit,
                                 config.depth_polarity == "near_dark")
    return torch.stack(rgb).float(), teacher


def _hidden(policy, images: torch.Tensor, chunk: int) -> torch.Tensor:
    """(n, 3, H, W) -> (n, hidden): encoder, then the projector's first linear (BatchNorm's input)."""
    model = policy.model
    return torch.cat([model.projector.fc1(model.encoder(images[lo:lo + chunk].float()))
                      for lo in range(0, len(images), chunk)])


def _normalised(policy, h: torch.Tensor, stats: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """(n, hidden) -> (n, D): the rest of the projector, BatchNorm with `stats` = (mean, biased var)."""
    proj = policy.model.projector
    return proj.fc2(proj.act(proj.normalize(h, *stats)))


@torch.no_grad()
def encode_as_in_training(policy, rgb: torch.Tensor, teacher: torch.Tensor, stats: dict | None = None,
                          chunk: int = ENCODER_CHUNK) -> tuple[np.ndarray, np.ndarray, dict]:
    """(n, 3, H, W) RGB frames and their teacher views -> (z_rgb (n, D), z_teacher (n, D), stats).

    Each view's BatchNorm uses its own statistics, as training does (the RGB batch and the teacher batch are
    normalised separately; the running statistics are not used): `stats` = {"rgb": (mean, var), "teacher":
    (mean, var)} of BatchNorm's input, or None to take them from these n frames (one BatchNorm batch: the
    large-batch limit of training's). Pass the statistics of the training data to encode held-out frames as
    the trained model's batches were. The encoder treats frames one by one and runs in chunks, in float32 whatever
    precision the model trained in (a bf16-trained model's training-side latents differ by bf16's rounding).
    """
    was_training = policy.training
    policy.eval()
    try:
        h = {"rgb": _hidden(policy, rgb, chunk), "teacher": _hidden(policy, teacher, chunk)}
        if stats is None:
            stats = {view: (x.mean(0), x.var(0, unbiased=False)) for view, x in h.items()}
        z = {view: _normalised(policy, x, stats[view]).float().numpy() for view, x in h.items()}
    finally:
        policy.train(was_training)
    return z["rgb"], z["teacher"], stats


def _cos(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cosine of (n, D) arrays (float64)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return (a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)


def view_std(images: torch.Tensor) -> float:
    """Mean over pixels of the std over frames of (n, 3, H, W) images' luma, in [0, 1] units."""
    w = torch.tensor(LUMA_WEIGHTS, dtype=torch.float64).view(1, 3, 1, 1)
    luma = (images.double() * w).sum(1)  # (n, H, W)
    return float(luma.std(0, unbiased=False).mean())


def agreement(z_rgb: np.ndarray, z_teacher: np.ndarray, episodes: np.ndarray, seed: int = 0) -> dict:
    """cos, cos_shuffled and each latent's rank and share (module docstring) of one model on one dataset."""
    cos = _cos(z_rgb, z_teacher)
    shuffled = np.random.default_rng(seed).permutation(len(z_teacher))
    out = {"n_frames": int(len(cos)), "cos": float(cos.mean()),
           "cos_shuffled": float(_cos(z_rgb, z_teacher[shuffled]).mean())}
    for name, z in (("rgb", z_rgb), ("teacher", z_teacher)):
        row = spread.latent_spread(z, episodes)
        out[name] = {"rank": row["effective_rank"], "share": row["between_episode_share"]}
    return out
