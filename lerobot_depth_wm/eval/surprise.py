"""Predictor surprise on plausible vs perturbed clips (seed paper, Sec. "Surprise evaluation protocol").

Definitions (what results.json / report.md report):
  - A clip is N + 1 frames o_s, o_{s+f}, ..., o_{s+Nf} of one episode with the N ground-truth action blocks
    between them (N = history_size, f = frameskip).
  - surprise(clip) = mean_D (pred - z_target)^2: the predictor's output at the last history position (given
    the N history latents and N action blocks) against the encoding of the clip's last frame. This equals
    `policy.surprise(images, action_blocks)`; evaluation computes it from the per-frame latent cache.
  - Perturbed versions of every clip (same actions):
      teleport     the target frame is replaced by a frame of the same episode at least `teleport_min_gap`
                   frames away (uniformly among those; the farthest frame if none is that far);
      reversal     history and target in reverse order (o_{s+Nf}, ..., o_s);
      brightness   the target frame's pixels shifted by `brightness_delta` (towards the brighter side for a
                   frame darker than mid-grey, the darker side otherwise), clipped to [0, 1], re-encoded;
      color_swap   the target frame's RGB channels permuted by `color_permutation`, re-encoded.
  - accuracy   = fraction of clips whose perturbed surprise is above the same clip's plausible surprise;
    AUROC      = P(perturbed surprise > plausible surprise) over all pairs (threshold-free, unpaired);
    separation = mean perturbed surprise - mean plausible surprise.
    "overall" pools the four types (each clip contributes one pair per type). Intervals: episode bootstrap.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from lerobot_depth_wm.eval.clips import Clips, episode_bounds, make_clips
from lerobot_depth_wm.eval.stats import Estimate, auroc, group_bootstrap

PERTURBATIONS = ("teleport", "reversal", "brightness", "color_swap")
IMAGE_PERTURBATIONS = ("brightness", "color_swap")  # need re-encoding; the others reuse cached latents


@dataclass(frozen=True)
class SurpriseSettings:
    """Perturbation strengths and clip sampling (all recorded in results.json).

    Args:
        teleport_min_gap: minimum distance in dataset frames between the true and the teleported target.
        brightness_delta: additive brightness jump in [0, 1] pixel units.
        color_permutation: channel order of the colour-swapped frame (a derangement of (0, 1, 2)).
        stride: frames between the starts of consecutive clips.
        max_clips: keep at most this many clips per dataset (seeded random subset); None keeps all.
        seed: for teleport targets and clip subsampling.
    """

    teleport_min_gap: int = 30
    brightness_delta: float = 0.3
    color_permutation: tuple[int, int, int] = (2, 0, 1)
    stride: int = 1
    max_clips: int | None = 2000
    seed: int = 0

    def __post_init__(self):
        if sorted(self.color_permutation) != [0, 1, 2] or any(i == c for i, c in enumerate(self.color_permutation)):
            raise ValueError(
                f"color_permutation must move every channel, e.g. (2, 0, 1); got {self.color_permutation}."
            )
        if not 0.0 < self.brightness_delta <= 1.0:
            raise ValueError(f"brightness_delta must be in (0, 1], got {self.brightness_delta}.")
        if self.teleport_min_gap < 1:
            raise ValueError(f"teleport_min_gap must be >= 1 frame, got {self.teleport_min_gap}.")

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------------------------- perturbations
def brightness_jump(images: torch.Tensor, delta: float) -> torch.Tensor:
    """(..., 3, H, W) in [0, 1] -> same, shifted by +delta (dark frames) or -delta (bright frames)."""
    mean = images.mean(dim=(-3, -2, -1), keepdim=True)
    sign = torch.where(mean < 0.5, 1.0, -1.0)
    return (images + sign * delta).clamp(0.0, 1.0)


def color_swap(images: torch.Tensor, permutation=(2, 0, 1)) -> torch.Tensor:
    """(..., 3, H, W) -> channels reordered by `permutation`."""
    return images[..., list(permutation), :, :]


def image_perturbations(settings: SurpriseSettings) -> dict:
    """name -> image transform; the data layer encodes every frame under each of them once."""
    return {
        "brightness": lambda x: brightness_jump(x, settings.brightness_delta),
        "color_swap": lambda x: color_swap(x, settings.color_permutation),
    }


def teleport_targets(clips: Clips, episode_index: np.ndarray, min_gap: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """(m,) dataset row of a frame of the same episode >= min_gap frames from each clip's target, and the
    number of clips whose episode is too short for that gap (they get the farthest frame instead)."""
    bounds = episode_bounds(episode_index)
    rng = np.random.default_rng(seed)
    out = np.empty(len(clips), dtype=np.int64)
    fallbacks = 0
    for k, (target, ep) in enumerate(zip(clips.frames[:, -1], clips.episode)):
        a, b = bounds[int(ep)]
        rows = np.arange(a, b)
        far = rows[np.abs(rows - target) >= min_gap]
        if len(far):
            out[k] = rng.choice(far)
        else:
            out[k] = rows[np.argmax(np.abs(rows - target))]
            fallbacks += 1
    return out, fallbacks


# ------------------------------------------------------------------------------------------------- metrics
def squared_error(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(m, D), (m, D) -> (m,) mean squared error over the latent dimension."""
    return ((np.asarray(pred, dtype=np.float64) - np.asarray(target, dtype=np.float64)) ** 2).mean(axis=-1)


@dataclass
class SurpriseScores:
    """Per-clip surprise: plausible (m,), perturbed {type: (m,)}, episode (m,) of each clip."""

    plausible: np.ndarray
    perturbed: dict[str, np.ndarray]
    episode: np.ndarray
    settings: dict = field(default_factory=dict)
    n_skipped_episodes: int = 0
    n_teleport_fallbacks: int = 0


def _metrics(plausible: np.ndarray, perturbed: np.ndarray, groups: np.ndarray, **kw) -> dict[str, Estimate]:
    """Accuracy, AUROC and separation of aligned (clip-paired) score arrays, with episode bootstrap."""
    return {
        "accuracy": group_bootstrap(lambda i: float((perturbed[i] > plausible[i]).mean()), groups, **kw),
        "auroc": group_bootstrap(lambda i: auroc(plausible[i], perturbed[i]), groups, **kw),
        "separation": group_bootstrap(lambda i: float(perturbed[i].mean() - plausible[i].mean()), groups, **kw),
        "mean_plausible": group_bootstrap(lambda i: float(plausible[i].mean()), groups, **kw),
        "mean_perturbed": group_bootstrap(lambda i: float(perturbed[i].mean()), groups, **kw),
    }


def surprise_metrics(scores: SurpriseScores, *, n_bootstrap: int = 1000, seed: int = 0) -> dict:
    """{"overall": {...}, "per_type": {type: {...}}, "n_clips", "skipped_episodes"} with Estimates as dicts."""
    kw = {"n_bootstrap": n_bootstrap, "seed": seed}
    types = list(scores.perturbed)
    per_type = {
        t: {k: v.to_dict() for k, v in _metrics(scores.plausible, scores.perturbed[t], scores.episode, **kw).items()}
        for t in types
    }
    pooled_plausible = np.concatenate([scores.plausible] * len(types))
    pooled_perturbed = np.concatenate([scores.perturbed[t] for t in types])
    pooled_groups = np.concatenate([scores.episode] * len(types))
    overall = _metrics(pooled_plausible, pooled_perturbed, pooled_groups, **kw)
    return {
        "overall": {k: v.to_dict() for k, v in overall.items()},
        "per_type": per_type,
        "n_clips": int(len(scores.plausible)),
        "skipped_episodes": int(scores.n_skipped_episodes),
        "teleport_fallbacks": int(scores.n_teleport_fallbacks),  # clips whose episode is shorter than the gap
        "settings": scores.settings,
    }


# ---------------------------------------------------------------------------------------- model-facing layer
@torch.no_grad()
def compute_surprise(encoded, model, settings: SurpriseSettings, batch_size: int = 256) -> SurpriseScores:
    """Per-clip plausible and perturbed surprise of `model` on one encoded dataset.

    Args:
        encoded: `EncodedDataset` (eval/data.py) with latents for "rgb" and each image perturbation.
        model: `EvalModel` (eval/data.py): history_size, frameskip, predict(latents, actions).
    """
    n, f = model.history_size, model.frameskip
    clips = make_clips(
        encoded.episode_index, n_steps=n + 1, n_blocks=n, frameskip=f,
        stride=settings.stride, max_clips=settings.max_clips, seed=settings.seed,
    )
    latents = encoded.latents["rgb"]  # (rows, D)
    teleport, fallbacks = teleport_targets(clips, encoded.episode_index, settings.teleport_min_gap, settings.seed)
    plausible, perturbed = [], {t: [] for t in PERTURBATIONS}
    for lo in range(0, len(clips), batch_size):
        frames = clips.frames[lo : lo + batch_size]  # (b, N + 1)
        actions = torch.as_tensor(encoded.actions[clips.actions[lo : lo + batch_size]])  # (b, N f, A)
        z = torch.as_tensor(latents[frames])  # (b, N + 1, D)
        pred = model.predict(z[:, :n], actions)[:, -1]  # (b, D): prediction of the target
        target_rows = frames[:, -1]
        plausible.append(squared_error(pred, z[:, -1]))
        perturbed["teleport"].append(squared_error(pred, latents[teleport[lo : lo + batch_size]]))
        z_rev = z.flip(1)  # (b, N + 1, D): o_{s+Nf}, ..., o_s
        pred_rev = model.predict(z_rev[:, :n], actions)[:, -1]
        perturbed["reversal"].append(squared_error(pred_rev, z_rev[:, -1]))
        for name in IMAGE_PERTURBATIONS:
            perturbed[name].append(squared_error(pred, encoded.latents[name][target_rows]))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    return SurpriseScores(
        plausible=cat(plausible),
        perturbed={t: cat(v) for t, v in perturbed.items()},
        episode=clips.episode,
        settings=settings.to_dict(),
        n_skipped_episodes=len(clips.skipped_episodes),
        n_teleport_fallbacks=fallbacks,
    )
