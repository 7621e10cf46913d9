"""DepthLewmPolicy: depth-regularized LeWorldModel as a LeRobot policy.

Training (`forward`): encode all T = N + 1 frames of each clip in one batched call, predict frames 1..N
from frames 0..N-1 and their action blocks (teacher-forced, causal), and minimise
    L = MSE(pred, z[:, 1:]) + sigreg_weight * SIGReg(z) + depth_weight * (1 - cos(z, sg[f(teacher)])),
with the teacher view the depth map (the paper) or, as a non-geometric control, the frame's grayscale
(`aux_teacher`, model/teacher_view.py). With `objective: motion` (the evaluation's supervised ceiling) the
loss is instead MSE(MotionHead(z_i, z_{i+1}), action block i): the encoder learns ego-motion directly.
Inference (RGB only): encode / predict / rollout / surprise / action_blocks (docs/architecture.md), and
`select_action`, which plans toward a goal image with CEM in latent space (receding horizon).

References: LeWM (Maes, Le Lidec, Scieur, LeCun, Balestriero, arXiv:2603.19312); the seed paper (depth
teacher, RepLinear) in shared/seed/.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections import deque
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_model as load_model_as_safetensor
from torch import Tensor

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.device_utils import resolve_safetensors_device

from lerobot_depth_wm import processor_depth_lewm  # noqa: F401  (registers the processor step saved pipelines name)
from lerobot_depth_wm.common.distributed import global_share, world_size
from lerobot_depth_wm.common.errors import BatchError, CheckpointError
from lerobot_depth_wm.common.precision import compute_dtype, cpu_description
from lerobot_depth_wm.common.pretrained_files import (
    SAFETENSORS_FIX,
    check_pretrained_files,
    load_config,
    read_safetensors_header,
)
from lerobot_depth_wm.configuration_depth_lewm import DepthLewmConfig
from lerobot_depth_wm.losses import SIGReg, depth_alignment_loss, prediction_loss
from lerobot_depth_wm.model.latent_stats import between_episode_share, effective_rank
from lerobot_depth_wm.model.planner import cem_plan
from lerobot_depth_wm.model.replinear import is_branch_key, merged_state_dict
from lerobot_depth_wm.model.teacher import encode_teacher, teacher_pass_dtype
from lerobot_depth_wm.model.teacher_view import grayscale_view
from lerobot_depth_wm.model.world_model import LeWorldModel
from lerobot_depth_wm.train import curves

NORMALIZER_EPS = 1e-8  # LeRobot's NormalizerProcessorStep default


def normalised_action_range(stats: dict, mode: NormalizationMode) -> list[list[float]]:
    """The dataset's action [min, max] per dimension mapped through the action normaliser -> [[low], [high]].

    Mirrors LeRobot's NormalizerProcessorStep: MEAN_STD (x - mean) / (std + eps), MIN_MAX to [-1, 1].
    """
    mode = NormalizationMode(mode)
    low, high = (np.asarray(stats[k], dtype=np.float64) for k in ("min", "max"))
    if mode is NormalizationMode.MEAN_STD:
        mean, std = (np.asarray(stats[k], dtype=np.float64) for k in ("mean", "std"))
        low, high = (low - mean) / (std + NORMALIZER_EPS), (high - mean) / (std + NORMALIZER_EPS)
    elif mode is NormalizationMode.MIN_MAX:
        low, high = -np.ones_like(low), np.ones_like(high)
    return [low.tolist(), high.tolist()]


class DepthLewmPolicy(PreTrainedPolicy):
    """LeWM world model + depth teacher. See DepthLewmConfig for every constant."""

    config_class = DepthLewmConfig
    name = "depth_lewm"

    def __init__(self, config: DepthLewmConfig, **kwargs):
        # `make_policy` passes dataset_stats= and dataset_meta=: normalisation lives in the processors; the
        # planner only records the action range from them (saved in config.json).
        super().__init__(config)
        config.validate_features()
        stats = (kwargs.get("dataset_stats") or {}).get(ACTION)
        if config.plan_action_range is None and stats is not None:
            config.plan_action_range = normalised_action_range(stats, config.normalization_mapping["ACTION"])
        self.config = config
        self.model = LeWorldModel(config)
        self.sigreg = SIGReg(
            config.sigreg_num_projections, config.sigreg_knots, config.sigreg_t_max, config.sigreg_seed, config.sigreg_scope
        )
        # Optimizer updates done so far; seeds SIGReg's directions (same on every rank, continues on resume)
        # and names the step in error messages.
        self.register_buffer("train_step", torch.zeros((), dtype=torch.long))
        self._goal: Tensor | None = None
        self._trained_in: str | None = None  # the precision of this process's training steps, once known
        self.reset()

    # LeRobot hooks -------------------------------------------------------------------------------------
    def get_optim_params(self) -> list[torch.nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]  # a frozen DINOv2 stays out

    def reset(self) -> None:
        """Clear the latent history and the action queue (call at every episode start; the goal stays)."""
        N, f = self.config.history_size, self.config.frameskip
        self._latents: deque[Tensor] = deque(maxlen=N)  # (B, D) each, one per model frame
        self._executed: deque[Tensor] = deque(maxlen=max(1, (N - 1) * f))  # (B, A) raw actions executed
        self._action_queue: deque[Tensor] = deque()  # (B, A) planned raw actions still to execute
        self._env_step = 0

    def push_model_to_hub(self, *args, **kwargs):
        """Upload a MERGED copy (no RepLinear branches); lerobot-train calls this at the end of a run."""
        from lerobot_depth_wm.hub.model_repo import push_policy_from_training

        return push_policy_from_training(self, *args, **kwargs)

    def merged(self) -> DepthLewmPolicy:
        """A new eval-mode policy with replinear_rank=0 whose float32 weights fold in every branch.

        It computes the same function as `self` in eval mode (relative error ~1e-6 in float32).
        """
        config = dataclasses.replace(self.config, replinear_rank=0, pretrained_path=None)
        merged = type(self)(config)
        merged.load_state_dict(merged_state_dict(self), strict=True)
        return merged.to(dtype=torch.float32, device=next(self.parameters()).device).eval()

    # Inference API (tensors in, tensors out) -----------------------------------------------------------
    def encode(self, images: Tensor) -> Tensor:
        """(B, T, 3, H, W) float RGB in [0, 1] -> (B, T, D) projector outputs."""
        return self.model.encode(images)

    def predict(self, latents: Tensor, action_blocks: Tensor) -> Tensor:
        """(B, N, D), (B, N, fA) -> (B, N, D): position i predicts latent i+1."""
        return self.model.predict(latents, action_blocks)

    def rollout(self, latents: Tensor, action_blocks: Tensor, horizon: int) -> Tensor:
        """(B, N, D), (B, N + h - 1, fA) -> (B, h, D), autoregressive, keeping the last N latents as context."""
        return self.model.rollout(latents, action_blocks, horizon)

    def surprise(self, images: Tensor, action_blocks: Tensor) -> Tensor:
        """(B, N+1, 3, H, W), (B, N, fA) -> (B,) mean squared error between predicted and encoded last frame."""
        return self.model.surprise(images, action_blocks)

    def action_blocks(self, actions: Tensor) -> Tensor:
        """(B, N*f, A) normalised raw actions -> (B, N, f*A)."""
        return self.model.action_blocks(actions)

    # Training ------------------------------------------------------------------------------------------
    def _require(self, batch: dict, key: str, fix: str) -> Tensor:
        if key not in batch:
            present = sorted(k for k in batch if isinstance(k, str) and not k.endswith("_is_pad"))
            raise BatchError(f"The batch has no `{key}` (keys: {present}). {fix}")
        return batch[key]

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        cfg = self.config
        N, f = cfg.history_size, cfg.frameskip
        step = int(self.train_step)
        rgb = self._require(batch, cfg.rgb_key, "Set --policy.rgb_key to the dataset's RGB camera key.")
        T = N + 1
        if rgb.ndim != 5 or rgb.shape[1] != T:
            raise BatchError(
                f"`{cfg.rgb_key}` has shape {tuple(rgb.shape)}; training needs clips (B, {T}, 3, H, W) of "
                f"history_size + 1 = {T} frames, which LeRobot loads from the policy's delta indices "
                "(lerobot-train does this; in Python pass delta_timestamps from resolve_delta_timestamps)."
            )
        self.model.check_images(rgb, cfg.rgb_key)
        B = rgb.shape[0]
        actions = self._require(batch, ACTION, "The dataset must provide `action`.")  # (B, N*f, A)
        if actions.ndim != 3 or actions.shape[1] != N * f:
            raise BatchError(
                f"`{ACTION}` has shape {tuple(actions.shape)}; expected (B, history_size x frameskip = {N * f}, "
                f"action_dim={self.model.action_dim})."
            )
        blocks = self.model.action_blocks(actions)  # (B, N, f*A)

        no_pad = torch.zeros(B, T, dtype=torch.bool, device=rgb.device)
        frame_valid = ~batch.get(f"{cfg.rgb_key}_is_pad", no_pad).bool()  # (B, T)
        action_pad = batch.get(f"{ACTION}_is_pad", torch.zeros(B, N * f, dtype=torch.bool, device=rgb.device))
        block_valid = ~action_pad.bool().view(B, N, f).any(-1)  # (B, N)
        input_valid = frame_valid[:, :N] & block_valid  # (B, N): frame i and its action block are real
        states = None
        if self.model.state_encoder is not None:
            states = self._require(batch, OBS_STATE, "use_state=True needs `observation.state`.")[:, :N]
            input_valid = input_valid & ~batch.get(f"{OBS_STATE}_is_pad", no_pad).bool()[:, :N]
        # Position i attends to inputs 0..i (causal), so it trains only if all of them are real: padding is a
        # prefix (clips look back from their last frame), and a padded input must not leak into later positions.
        pred_valid = input_valid.int().cumprod(1).bool() & frame_valid[:, 1:]  # (B, N): inputs and target real

        # Padded frames are encoded (one batched call) but enter no loss and no BatchNorm statistics.
        z = self.model.encode(rgb, mask=frame_valid)  # (B, T, D)
        if cfg.objective == "motion":  # the supervised ceiling: the block between frames i and i+1 from both
            pair_valid = frame_valid[:, :N] & frame_valid[:, 1:] & block_valid  # (B, N)
            motion = self.model.motion_head(z[:, :N], z[:, 1:])  # (B, N, f*A)
            terms = {"motion_loss": prediction_loss(motion, blocks, pair_valid)}
            counts = {"motion_loss": pair_valid.sum()}
        else:
            pred = self.model.predict(z[:, :N], blocks, states, mask=pred_valid)  # (B, N, D)
            # sigreg_scope="global": SIGReg of the batch of all ranks in training; held-out evaluation (which
            # LeRobot runs on every rank with possibly unequal batch counts) stays per-rank so it can never
            # wait on a collective.
            terms = {"pred_loss": prediction_loss(pred, z[:, 1:], pred_valid),
                     "sigreg_loss": self.sigreg(z, frame_valid, step=step, sync=None if self.training else False)}
            counts = {"pred_loss": pred_valid.sum()}  # real items behind each masked mean

        if cfg.depth_weight > 0:
            teacher, teacher_valid = self._teacher_view(batch, rgb, frame_valid)  # (B, T, 3, H, W), (B, T)
            # Teacher branch: stop-gradient, BatchNorm running stats untouched, inference mode (bf16 where fast).
            z_teacher = encode_teacher(
                self.model, teacher, teacher_valid, teacher_pass_dtype(cfg.teacher_dtype, rgb.device), z.dtype
            )
            terms[f"{cfg.aux_teacher}_loss"] = depth_alignment_loss(z, z_teacher, teacher_valid)
            counts[f"{cfg.aux_teacher}_loss"] = teacher_valid.sum()

        if self.training and cfg.sigreg_scope == "global" and world_size() > 1:
            # Masked means of the global batch: scale each rank's mean by its share of the real items, so
            # DDP's gradient average (and LeRobot's logged average over ranks) is the global-batch mean.
            share = global_share(torch.stack(list(counts.values())))  # (k,)
            for i, name in enumerate(counts):
                terms[name] = terms[name] * share[i]
        if cfg.objective == "motion":
            loss = terms["motion_loss"]
        else:
            loss = terms["pred_loss"] + cfg.sigreg_weight * terms["sigreg_loss"]
        if cfg.depth_weight > 0:
            loss = loss + cfg.depth_weight * terms[f"{cfg.aux_teacher}_loss"]

        with torch.no_grad():  # collapse monitor on the real frames
            flat = torch.nan_to_num(z.detach().float()[frame_valid])  # (n, D); NaN is reported below
            terms["latent_std"] = flat.std(0).mean() if flat.shape[0] > 1 else flat.new_zeros(())
            finite = torch.stack([torch.isfinite(rgb).all(), torch.isfinite(actions).all(), torch.isfinite(loss.detach())])
        values = torch.stack([v.detach().float() for v in terms.values()]).tolist()  # one device sync
        finite_flags = finite.tolist()
        if not all(finite_flags):
            raise BatchError(self._non_finite_message(batch, step, {cfg.rgb_key: rgb, ACTION: actions}, finite_flags[-1]))
        logs = dict(zip(terms, values, strict=True))
        logs.update(self._spread_logs(flat.cpu(), batch, frame_valid.cpu()))
        if self.training:
            if self._trained_in is None:  # the first training step of this process: say what it trains in
                self._trained_in = compute_dtype(rgb.device, z.dtype)
                where = cpu_description() if rgb.device.type == "cpu" else str(rgb.device)
                logging.info(f"depth_lewm trains in {self._trained_in} (policy.dtype={cfg.dtype}) on {where}")
            self.train_step += 1
            curves.record(int(self.train_step), logs)
        return loss, logs

    def _spread_logs(self, flat: Tensor, batch: dict, frame_valid: Tensor) -> dict[str, float]:
        """What tells a collapsed batch from a learning one (model/latent_stats.py, eval/spread.py use the same):
        effective_rank of the batch's frames, episode_share (their between-episode variance share; the frames
        of one clip share an episode, so with one clip per episode it is the between-clip share), and
        sigreg_floor, the SIGReg statistic's expected value for a Gaussian batch (sigreg_loss near it: SIGReg
        is satisfied, or, at a small batch, cannot tell)."""
        logs = {"effective_rank": effective_rank(flat) if flat.shape[0] > 1 else 0.0,
                "sigreg_floor": self.sigreg.gaussian_floor()}
        episodes = batch.get("episode_index")
        if isinstance(episodes, Tensor) and episodes.numel() == frame_valid.shape[0]:
            per_frame = episodes.reshape(-1, 1).cpu().expand(frame_valid.shape)[frame_valid]  # (n,)
            logs["episode_share"] = between_episode_share(flat, per_frame) if flat.shape[0] > 1 else 0.0
        return logs

    def _teacher_view(self, batch: dict[str, Tensor], rgb: Tensor, frame_valid: Tensor) -> tuple[Tensor, Tensor]:
        """The teacher's images (model/teacher_view.py) and the frames where they are real."""
        cfg = self.config
        if cfg.aux_teacher == "grayscale":
            return grayscale_view(rgb), frame_valid
        depth = self._require(
            batch,
            cfg.depth_key,
            f"depth_weight={cfg.depth_weight} needs the depth map; pass --policy.depth_key=<key> or "
            "--policy.depth_weight=0 (vanilla LeWM).",
        )
        if depth.ndim == 5 and depth.shape[2] == 1:
            raise BatchError(
                f"`{cfg.depth_key}` is still a 1-channel depth map {tuple(depth.shape)}: run the batch through "
                "the policy's preprocessor (its depth-to-grayscale step) before forward."
            )
        self.model.check_images(depth, cfg.depth_key)
        no_pad = torch.zeros_like(frame_valid)
        return depth, frame_valid & ~batch.get(f"{cfg.depth_key}_is_pad", no_pad).bool()

    @staticmethod
    def _non_finite_message(batch: dict, step: int, inputs: dict[str, Tensor], loss_finite: bool) -> str:
        for key, value in inputs.items():
            bad_rows = (~torch.isfinite(value.flatten(1))).any(1)
            if bad_rows.any():
                rows = bad_rows.nonzero().flatten().tolist()
                where = ", ".join(
                    f"{name} {batch[name][rows].tolist()}" for name in ("episode_index", "index") if name in batch
                )
                return (
                    f"NaN/inf at training step {step + 1} in `{key}` (batch rows {rows}{'; ' + where if where else ''}). "
                    "Training stops before the optimizer step, so no checkpoint holds NaN weights. Fix or drop those "
                    "frames in the dataset (the converter's validation names bad frames)."
                )
        return (
            f"The loss became NaN/inf at training step {step + 1} with finite inputs"
            f"{' (loss is ' + ('finite' if loss_finite else 'non-finite') + ')'}. Training stops before the optimizer "
            "step, so no checkpoint holds NaN weights. Lower --policy.optimizer_lr or resume from the last checkpoint."
        )

    # Planning ------------------------------------------------------------------------------------------
    def _current_frame(self, batch: dict[str, Tensor], key: str) -> Tensor:
        img = batch[key]
        if img.ndim == 3:
            img = img.unsqueeze(0)  # (1, 3, H, W)
        if img.ndim == 5:
            img = img[:, -1]  # the latest frame of a clip
        return img  # (B, 3, H, W)

    @torch.no_grad()
    def set_goal(self, images: Tensor) -> None:
        """Goal image(s) (B, 3, H, W) or (3, H, W), float RGB in [0, 1], used when a batch has no goal key."""
        images = images.unsqueeze(0) if images.ndim == 3 else images
        self._goal = self.model.encode(images.unsqueeze(1))[:, 0]  # (B, D)

    def _goal_latent(self, batch: dict[str, Tensor]) -> Tensor:
        if self.config.goal_key in batch:
            return self.model.encode(self._current_frame(batch, self.config.goal_key).unsqueeze(1))[:, 0]
        if self._goal is None:
            raise BatchError(
                f"Planning needs a goal: put a goal image under `{self.config.goal_key}` in the batch "
                "(--policy.goal_key) or call policy.set_goal(images)."
            )
        return self._goal

    def _plan(self, latents: list[Tensor], goal: Tensor) -> Tensor:
        """CEM from the stored history; returns (B, cem_horizon, fA) planned blocks."""
        cfg = self.config
        f = cfg.frameskip
        n = min(len(latents), len(self._executed) // f + 1)
        history = torch.stack(latents[-n:], dim=1)  # (B, n, D)
        executed = list(self._executed)[len(self._executed) - (n - 1) * f :] if n > 1 else []
        B = history.shape[0]
        fA = f * self.model.action_dim
        past = (
            torch.stack(executed, dim=1).reshape(B, n - 1, fA)
            if executed
            else history.new_zeros(B, 0, fA)
        )
        if goal.shape[0] != B:
            goal = goal.expand(B, -1)
        action_range = None
        if cfg.plan_action_range is not None:  # per raw action -> per block of f actions: (2, fA)
            action_range = history.new_tensor(cfg.plan_action_range).repeat(1, f)
        return cem_plan(
            self.model.predict,
            history,
            past.to(history.dtype),
            goal,
            horizon=cfg.cem_horizon,
            num_samples=cfg.cem_samples,
            num_elites=cfg.cem_elites,
            num_iterations=cfg.cem_iterations,
            init_std=cfg.cem_init_std,
            max_context=cfg.history_size,
            action_range=action_range,
        )

    def _chunk(self, plan: Tensor) -> Tensor:
        """First `cem_receding_horizon` planned blocks as raw actions (B, r*f, A)."""
        r, A = self.config.cem_receding_horizon, self.model.action_dim
        return plan[:, :r].reshape(plan.shape[0], -1, A)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Plan from the stored history plus the batch's current frame (history is not modified).

        Returns (B, cem_receding_horizon * frameskip, A) normalised actions (the postprocessor unnormalises).
        """
        if self.model.state_encoder is not None:
            raise BatchError("Planning needs future states when use_state=True; use a policy trained with use_state=false.")
        z_now = self.model.encode(self._current_frame(batch, self.config.rgb_key).unsqueeze(1))[:, 0]
        return self._chunk(self._plan([*self._latents, z_now], self._goal_latent(batch)))

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One normalised action (B, A). Encodes a frame every `frameskip` calls; replans when the queue is empty."""
        if self.model.state_encoder is not None:
            raise BatchError("Planning needs future states when use_state=True; use a policy trained with use_state=false.")
        if self._env_step % self.config.frameskip == 0:
            self._latents.append(self.model.encode(self._current_frame(batch, self.config.rgb_key).unsqueeze(1))[:, 0])
        if not self._action_queue:
            chunk = self._chunk(self._plan(list(self._latents), self._goal_latent(batch)))  # (B, r*f, A)
            self._action_queue.extend(chunk.unbind(1))
        action = self._action_queue.popleft()
        self._executed.append(action)
        self._env_step += 1
        return action

    # Safe loading --------------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None, **kwargs):
        """Strict loading: foreign types, pickled weights, missing / unexpected / mis-shaped tensors and
        unmerged branches under a merged config all raise CheckpointError naming the keys."""
        kwargs.pop("strict", None)
        cli_overrides = kwargs.pop("cli_overrides", [])
        model_id = str(pretrained_name_or_path)
        if os.path.isdir(model_id):
            check_pretrained_files(Path(model_id), merged=False)
        if config is None:
            config = load_config(
                model_id,
                **{k: kwargs[k] for k in ("force_download", "resume_download", "proxies", "token", "cache_dir",
                                         "local_files_only", "revision") if k in kwargs},
                cli_overrides=cli_overrides,
            )
        if not isinstance(config, DepthLewmConfig):
            raise CheckpointError(
                f"{model_id} holds a `{getattr(config, 'type', type(config).__name__)}` policy, not `depth_lewm`; "
                "load it with its own policy class."
            )
        return super().from_pretrained(model_id, config=config, strict=True, **kwargs)

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        found = read_safetensors_header(model_file)  # a truncated or garbled file: CheckpointError naming it
        unexpected = sorted(set(found) - set(expected))
        missing = sorted(set(expected) - set(found))
        branches = [k for k in unexpected if is_branch_key(k)]
        if branches and model.config.replinear_rank == 0:
            raise CheckpointError(
                f"{model_file} holds {len(branches)} RepLinear branch tensors (e.g. {branches[:2]}) but its config "
                "says replinear_rank=0. Export the training checkpoint with `depth-wm export CHECKPOINT_DIR OUT_DIR` "
                "(merge_policy) instead of editing config.json."
            )
        if missing or unexpected:
            raise CheckpointError(
                f"{model_file} does not match the depth_lewm architecture of its config.json: missing keys "
                f"{missing[:10]}{' ...' if len(missing) > 10 else ''}, unexpected keys "
                f"{unexpected[:10]}{' ...' if len(unexpected) > 10 else ''}. Was config.json edited, or the "
                "weights written by another version?"
            )
        wrong = sorted(k for k in expected if expected[k] != found[k])
        if wrong:
            detail = ", ".join(f"{k}: file {found[k]} vs model {expected[k]}" for k in wrong[:5])
            raise CheckpointError(f"{model_file}: tensor shapes do not match the config: {detail}.")
        try:
            load_model_as_safetensor(model, model_file, strict=True, device=resolve_safetensors_device(map_location))
        except SafetensorError as err:  # bytes that the header accepts but the tensors do not (e.g. a bad dtype)
            raise CheckpointError(f"{model_file}: {SAFETENSORS_FIX} ({err}).") from err
        return model
