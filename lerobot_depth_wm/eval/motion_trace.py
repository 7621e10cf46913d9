"""Motion trace: where a model keeps the ego-motion, in the encoder, the projected latent or the predictor.

Over one long schedule the projected latent's VO skill can fall while its rank grows (docs/results/scaling/).
Three measures per (model, dataset), next to the suite's VO skill on the projected latent z, say where the
motion went:

  vo_skill_cls    held-out VO skill of the same frozen-feature probe (eval/vo_probe.py, the suite's splits,
                  gap and `probe_train`) on the encoder's CLS output, before the projector. CLS high while z
                  falls: the projector drops motion that the encoder still holds; both falling: the encoder does.
  relative_step   E||z_{t+f} - z_t||^2 over frames one model step (f = frameskip) apart in an episode, over
                  E||z_a - z_b||^2 over all pairs of frames of the dataset (2 x the total variance): how far the
                  latent moves in one model step in units of its spread. Near 0: consecutive model frames look
                  alike to the latent (it holds what stays, not what moves); 1: they are as far apart as any two.
  action_gain     1 - E||pred(z_hist, a) - z_next||^2 / E||pred(z_hist, a') - z_next||^2 over clips of
                  history + 1 model steps, a' the action blocks of another clip (a seeded permutation): the
                  share of the predictor's error that the true actions remove. 0: the predictor ignores the
                  actions (AdaLN-zero at initialisation); near 1: without them it cannot predict. Episode
                  bootstrap interval.

A latent that carries less motion in z while action_gain rises has handed the motion to the action input: the
prediction loss no longer needs z_{t+f} - z_t to say how the robot moved, since the predictor is told.
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_depth_wm.eval.clips import episode_bounds, make_clips
from lerobot_depth_wm.eval.stats import DEFAULT_N_BOOTSTRAP, Estimate, group_bootstrap

ACTION_GAIN_MAX_CLIPS = 600  # as the suite's surprise metric: a seeded subset of clips per dataset
PREDICT_BATCH = 256  # clips per predictor call (memory only)


def relative_step(z: np.ndarray, episode_index: np.ndarray, gap: int) -> float:
    """E||z_{t+gap} - z_t||^2 within episodes / (2 * total variance of z): 0 = still, 1 = as far as any two frames.

    Args:
        z: (n, D) per-frame latents in dataset order.
        episode_index: (n,) episode of each frame (contiguous rows).
        gap: frames between the two of a pair (the model step: frameskip).
    """
    z = np.asarray(z, dtype=np.float64)
    steps = [z[a + gap : b] - z[a : b - gap] for a, b in episode_bounds(episode_index).values() if b - a > gap]
    if not steps:
        raise ValueError(f"no episode is longer than the gap of {gap} frames")
    step = np.concatenate(steps)  # (pairs, D)
    spread = 2.0 * z.var(axis=0).sum()  # E||z_a - z_b||^2 over independent draws of two frames
    return float((step**2).sum(axis=1).mean() / spread) if spread > 0 else float("nan")


@torch.no_grad()
def action_gain(encoded, model, *, max_clips: int = ACTION_GAIN_MAX_CLIPS, seed: int = 0,
                n_bootstrap: int = DEFAULT_N_BOOTSTRAP) -> Estimate:
    """1 - MSE with the clips' own action blocks / MSE with another clip's, of the predictor's last position.

    Args:
        encoded: `EncodedDataset` (eval/data.py) with "rgb" latents and normalised actions.
        model: `EvalModel` (eval/data.py): history_size, frameskip, predict(latents, actions).
    """
    n, f = model.history_size, model.frameskip
    clips = make_clips(encoded.episode_index, n_steps=n + 1, n_blocks=n, frameskip=f, max_clips=max_clips, seed=seed)
    if len(clips) < 2:
        nan = float("nan")
        return Estimate(nan, nan, nan, len(clips), 0, "fewer than two clips")
    other = np.random.default_rng(seed).permutation(len(clips))
    fixed = other == np.arange(len(clips))
    other[fixed] = (other[fixed] + 1) % len(clips)  # no clip keeps its own actions
    latents = encoded.latents["rgb"]
    own, swapped = [], []
    for lo in range(0, len(clips), PREDICT_BATCH):
        rows = slice(lo, lo + PREDICT_BATCH)
        z = torch.as_tensor(latents[clips.frames[rows]])  # (b, N + 1, D)
        for actions, out in ((clips.actions[rows], own), (clips.actions[other[rows]], swapped)):
            pred = model.predict(z[:, :n], torch.as_tensor(encoded.actions[actions]))[:, -1]  # (b, D)
            out.append(((pred - z[:, -1]) ** 2).mean(dim=1).numpy())
    own_err, swapped_err = np.concatenate(own), np.concatenate(swapped)  # (clips,)
    return group_bootstrap(lambda i: 1.0 - own_err[i].mean() / swapped_err[i].mean(), clips.episode,
                           n_bootstrap=n_bootstrap, seed=seed)

