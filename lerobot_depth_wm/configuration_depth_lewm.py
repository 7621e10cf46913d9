"""Configuration of the depth-regularized LeWorldModel policy (`--policy.type=depth_lewm`).

The defaults are the paper's real-data model (see shared/notes/method.md): LeWM (Maes et al., 2026,
arXiv:2603.19312) with a ViT-Tiny/14 encoder at 224 px, a 6-layer AdaLN-zero predictor over a history of 3
frames, SIGReg, plus the seed paper's depth teacher and RepLinear branches. The vanilla LeWM baseline is the
same config with `depth_weight=0` and `replinear_rank=0` (configs/vanilla_lewm_paper.json).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamWConfig, LRSchedulerConfig, OptimizerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.common.precision import auto_dtype
from lerobot_depth_wm.model.teacher_view import AUX_TEACHERS

ENCODER_TYPES = ("vit", "dinov2")
DEPTH_UNITS = ("mm", "m")
DEPTH_POLARITIES = ("near_dark", "near_bright")
DTYPES = ("auto", "float32", "bfloat16")
TEACHER_DTYPES = DTYPES
SIGREG_SCOPES = ("global", "local")
OBJECTIVES = ("jepa", "motion")


@LRSchedulerConfig.register_subclass("lewm_cosine")
@dataclass
class LewmCosineSchedulerConfig(LRSchedulerConfig):
    """LeWM's schedule: linear warm-up over `warmup_fraction` of all steps, then cosine decay to 0.

    LeRobot's `cosine_annealing_with_warmup` needs an absolute warm-up length; LeWM states it as a fraction
    of the run, which is only known when the scheduler is built (`num_training_steps`). An explicit
    `num_warmup_steps` overrides the fraction. Stepped every optimizer step (LeRobot does that).
    """

    warmup_fraction: float = 0.01
    num_warmup_steps: int | None = None

    def warmup_steps(self, num_training_steps: int) -> int:
        if self.num_warmup_steps is not None:
            return self.num_warmup_steps
        return max(1, round(self.warmup_fraction * num_training_steps))

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        warmup = self.warmup_steps(num_training_steps)

        def lr_lambda(step: int) -> float:
            if step < warmup:
                return (step + 1) / warmup  # the first update already uses a non-zero lr
            progress = (step - warmup) / max(1, num_training_steps - warmup)
            return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))

        return LambdaLR(optimizer, lr_lambda, -1)


@OptimizerConfig.register_subclass("lewm_adamw")
@dataclass
class LewmAdamWConfig(AdamWConfig):
    """LeRobot's AdamW with PyTorch's fused kernel: one pass over all parameters per step.

    LeRobot's `adamw` builds PyTorch's default (multi-tensor "foreach") AdamW, which walks the ~250 parameter
    tensors of this model in several element-wise passes; the fused kernel does the same update in one (on a
    2-core CPU 13 ms against 44.5 ms per step; training steps 1.03-1.05x as fast, benchmarks/RESULTS.md).
    Same update up to float rounding. `fused` reaches `torch.optim.AdamW` as LeRobot passes every field.
    """

    fused: bool = True


@PreTrainedConfig.register_subclass("depth_lewm")
@dataclass
class DepthLewmConfig(PreTrainedConfig):
    """Depth-regularized LeWM: a JEPA world model trained on video + actions, depth as a training-only teacher.

    Inputs: `rgb_key` clips of `history_size + 1` frames, `frameskip` dataset steps apart, ending at the
    sampled frame (clips look back only, see `observation_delta_indices`), at `image_size` x `image_size` (float RGB in [0, 1]; images of another size raise a BatchError naming the
    key and both sizes: they are NOT resized; convert the dataset at the configured size or change
    `image_size`), and the `history_size * frameskip` raw actions in between (z-scored by the
    preprocessor). `depth_key` is read only when `depth_weight > 0` and
    `aux_teacher='depth'`.

    Args (encoder):
        image_size: Square input size in pixels (paper 224). Must be a multiple of `patch_size`.
        patch_size: ViT patch size (paper 14: 16x16 patches at 224 px).
        encoder_depth: ViT blocks (ViT-Tiny: 12).
        encoder_heads: ViT attention heads (ViT-Tiny: 3 x 64).
        encoder_mlp_dim: ViT MLP width (ViT-Tiny: 768). Not in the issue's list; the CPU configs shrink it.
        embed_dim: ViT width and latent size D (192).
        projector_hidden_dim: Hidden width of both BatchNorm MLP projectors (2048).
        encoder_type: "vit" (LeWM's encoder trained from scratch) or "dinov2": a frozen pretrained
            DINOv2 (transformers `Dinov2Model`, CLS token of the last layer) whose width is mapped to
            `embed_dim` by the (trained) projector; the non-LeWM reference of the seed paper.
        dinov2_path: Local folder (or Hub id, when online) of the DINOv2 weights; required for "dinov2".
        dinov2_architecture: Not set by users: the backbone's transformers config, recorded when it is first
            loaded from `dinov2_path`. A saved policy rebuilds the backbone from it and takes the weights from
            its own model.safetensors, so a shared DINOv2 reference loads without the original folder.

    Args (predictor):
        predictor_depth: AdaLN-zero transformer blocks (6).
        predictor_heads: Attention heads (16).
        predictor_head_dim: Width per head (64; inner width 16 x 64 = 1024, wider than the 192 tokens).
        predictor_mlp_dim: MLP width (2048).
        predictor_dropout: Dropout on attention weights, attention output and MLP (0.1).
        history_size: N, context frames; the model predicts frame i+1 from frames <= i (3).
        frameskip: f, dataset steps between two model frames; the f raw actions in between form one
            action block of f * action_dim values (default 1 for 10 Hz data; LeWM used 5 in simulation).
        action_embed_dim: Width of the first per-step linear of the action encoder (LeWM: 10).
        action_mlp_dim: Hidden width of the action encoder MLP (LeWM: 4 x 192 = 768).
        use_state: Also condition the predictor on `observation.state` (z-scored) by adding a state
            embedding to each step's action embedding. Off by default: the paper conditions on actions
            only. `rollout` and CEM planning need future states and therefore refuse `use_state=True`.

    Args (losses):
        objective: "jepa" (LeWM and the paper: next-latent prediction + SIGReg [+ the teacher term]) or
            "motion", the supervised ceiling of the evaluation (model/motion_head.py): the same encoder +
            projector trained to regress the action block between consecutive model frames from their two
            latents; no predictor loss, no SIGReg, no teacher (depth_weight must be 0). Not a world model:
            only its latents' VO skill is meaningful.
        sigreg_weight: Weight of SIGReg (LeWM: 0.09).
        sigreg_num_projections: M random unit directions, fresh each step (1024).
        sigreg_knots: Quadrature knots on [0, sigreg_t_max] (17).
        sigreg_t_max: Upper end of the knot range (3.0).
        sigreg_seed: Base seed of the directions; step k uses seed + k on every rank (distributed SIGReg).
        sigreg_scope: Which batch the batch statistics describe under multi-process training (DDP):
            "global" (default, the paper's single-GPU run): SIGReg's statistic, the projector's BatchNorm
            statistics and the masked loss means are taken over the global batch (all ranks), so N ranks x
            batch b train exactly like one process with batch N x b. SIGReg is n x (ECF error) with n = the
            global batch, so at a fixed per-rank batch its pull grows with the world size; keep the global
            batch fixed (per-rank batch = B / N) to stay comparable with a 1-GPU run at batch B.
            "local" (LeWM's released per-GPU code, plain DDP): every rank uses its own batch (n = per-rank
            batch, per-rank BatchNorm) and DDP averages the ranks' gradients; the strength stays that of
            one GPU at the per-rank batch whatever the world size. Identical in a single process.
        depth_weight: Weight of the teacher alignment loss 1 - cos(f(rgb), sg[f(teacher view)]) (0.1; 0 =
            vanilla, no teacher).
        aux_teacher: The teacher view (model/teacher_view.py): "depth" (the paper: the depth map, which the
            batch must then hold) or "grayscale" (the non-geometric control: the same RGB frame's luma on 3
            channels, derived in the model, no depth needed). Same encoder, stop-gradient and weight.
        depth_cutoff_m: Depth is clipped to [0, depth_cutoff_m] metres and scaled to [0, 1] (paper: 1 m).
        depth_unit: Unit LeRobot hands depth maps in: "mm" (LeRobot's default `depth_output_unit`) or "m"
            (when training with `--dataset.depth_output_unit=m`).
        depth_polarity: "near_dark" (paper: near = 0 = black, far or invalid = 1 = white) or "near_bright".
        teacher_dtype: Precision of the stop-gradient teacher pass (it runs in inference mode): "auto" =
            bfloat16 where the device has fast bf16 matmuls (CUDA; CPUs with AMX or AVX512-BF16,
            common/precision.py), float32 elsewhere (bf16 is emulated and slower there);
            "bfloat16"; or "float32" (the exact teacher, also under a bf16 `dtype`). The loss differs from
            the float32 teacher's by bf16 rounding only (a test pins it); not in the paper, a speed choice.
        replinear_rank: Rank of the training-only low-rank branch on every predictor MLP up/down
            projection (16; 0 = plain linears, the vanilla and the exported architecture).
        replinear_scale: s in y = W x + b + s * B(A x) (1.0).

    Args (planning, `select_action`):
        goal_key: Batch key holding a goal image (float RGB in [0, 1], like `rgb_key`); when absent from a
            batch, the goal given to `set_goal(images)` is used.
        cem_samples: Action sequences sampled per CEM iteration (LeWM: 300).
        cem_elites: Lowest-cost samples refitting the Gaussian (LeWM: 30).
        cem_horizon: Planned action blocks (LeWM: 5); the cost is the terminal latent distance to the goal.
        cem_iterations: CEM iterations per plan (30).
        cem_init_std: Initial std of the sampling Gaussian, in normalised action units (1.0).
        cem_receding_horizon: Planned blocks executed before re-planning (1 = replan every block).
        plan_action_range: Not set by users: [[low...], [high...]], the training dataset's action min / max
            in normalised units, recorded at construction from the dataset statistics. CEM samples (and so
            the plans) are clipped to it, so a closed loop never commands what the robot never did. None
            (a policy built without statistics) plans unclipped.

    Args (optimisation, LeWM's released recipe):
        optimizer_lr: AdamW learning rate (5e-5).
        optimizer_weight_decay: AdamW weight decay (1e-3).
        optimizer_betas: AdamW betas ((0.9, 0.999)).
        optimizer_grad_clip_norm: Gradient clipping norm (1.0).
        scheduler_warmup_fraction: Linear warm-up over this fraction of the run, then cosine to 0 (0.01).
        dtype: Mixed precision used by lerobot-train (it reads `policy.dtype`): "bfloat16" (autocast),
            "float32", or "auto" = bfloat16 where the device has fast bf16 matmuls (CUDA; CPUs with AMX or
            AVX512-BF16, ~2x faster steps there), float32 elsewhere (an AVX2-only CPU); resolved at
            construction, so config.json records what the run trained in. SIGReg always runs in float32.

    Args (data path under lerobot-train, no effect on the model):
        frame_cache_mb: Decoded-frame cache (train/frame_cache.py): each video file is decoded once, in
            full, and its frames are served from memory, up to this many MiB per process (each DataLoader
            worker has its own). 0 = off (LeRobot seeks and decodes every clip). The same frames as
            LeRobot's PyAV decoder, bit for bit; only `--dataset.video_backend=pyav` runs use it.
    """

    # Encoder
    image_size: int = 224
    patch_size: int = 14
    encoder_depth: int = 12
    encoder_heads: int = 3
    encoder_mlp_dim: int = 768
    embed_dim: int = 192
    projector_hidden_dim: int = 2048
    encoder_type: str = "vit"
    dinov2_path: str | None = None
    dinov2_architecture: dict | None = None

    # Predictor and action conditioning
    predictor_depth: int = 6
    predictor_heads: int = 16
    predictor_head_dim: int = 64
    predictor_mlp_dim: int = 2048
    predictor_dropout: float = 0.1
    history_size: int = 3
    frameskip: int = 1
    action_embed_dim: int = 10
    action_mlp_dim: int = 768
    use_state: bool = False

    # Losses
    objective: str = "jepa"
    sigreg_weight: float = 0.09
    sigreg_num_projections: int = 1024
    sigreg_knots: int = 17
    sigreg_t_max: float = 3.0
    sigreg_seed: int = 0
    sigreg_scope: str = "global"
    depth_weight: float = 0.1
    aux_teacher: str = "depth"
    depth_cutoff_m: float = 1.0
    depth_unit: str = "mm"
    depth_polarity: str = "near_dark"
    teacher_dtype: str = "auto"
    replinear_rank: int = 16
    replinear_scale: float = 1.0

    # Keys
    rgb_key: str = "observation.images.rgb"
    depth_key: str = "observation.images.depth"
    goal_key: str = "observation.images.goal"

    # Planning
    cem_samples: int = 300
    cem_elites: int = 30
    cem_horizon: int = 5
    cem_iterations: int = 30
    cem_init_std: float = 1.0
    cem_receding_horizon: int = 1
    plan_action_range: list[list[float]] | None = None

    # Optimisation
    optimizer_lr: float = 5e-5
    optimizer_weight_decay: float = 1e-3
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_fraction: float = 0.01
    dtype: str = "auto"

    # Data path
    frame_cache_mb: int = 0

    # Pixels are normalised with ImageNet mean/std inside the model; depth is converted by its own
    # processor step; so the normaliser leaves every VISUAL feature untouched (LeRobot's
    # `use_imagenet_stats` then has no effect on this policy).
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = (
            "image_size", "patch_size", "encoder_depth", "encoder_heads", "encoder_mlp_dim", "embed_dim",
            "projector_hidden_dim", "predictor_depth", "predictor_heads", "predictor_head_dim",
            "predictor_mlp_dim", "history_size", "frameskip", "action_embed_dim", "action_mlp_dim",
            "sigreg_num_projections", "cem_samples", "cem_elites", "cem_horizon", "cem_iterations",
            "cem_receding_horizon",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"`{name}` must be a positive integer. Got {name}={value!r}.")
        if self.image_size % self.patch_size != 0:
            below = self.image_size // self.patch_size * self.patch_size
            nearest = " or ".join(str(s) for s in (below, below + self.patch_size) if s > 0)
            raise ConfigError(
                f"`image_size` must be a multiple of `patch_size`: use {nearest}. Got image_size={self.image_size}, "
                f"patch_size={self.patch_size}."
            )
        if self.embed_dim % self.encoder_heads != 0:
            raise ConfigError(
                f"`embed_dim` must be divisible by `encoder_heads`. Got embed_dim={self.embed_dim}, "
                f"encoder_heads={self.encoder_heads}."
            )
        if self.sigreg_knots < 2:
            raise ConfigError(f"`sigreg_knots` must be >= 2 (trapezoid rule). Got sigreg_knots={self.sigreg_knots}.")
        if not self.sigreg_t_max > 0:
            raise ConfigError(f"`sigreg_t_max` must be > 0. Got sigreg_t_max={self.sigreg_t_max}.")
        for name in ("sigreg_weight", "depth_weight"):
            if getattr(self, name) < 0:
                raise ConfigError(f"`{name}` must be >= 0. Got {name}={getattr(self, name)}.")
        if not 0.0 <= self.predictor_dropout < 1.0:
            raise ConfigError(f"`predictor_dropout` must be in [0, 1). Got predictor_dropout={self.predictor_dropout}.")
        if not self.depth_cutoff_m > 0:
            raise ConfigError(f"`depth_cutoff_m` must be > 0 metres. Got depth_cutoff_m={self.depth_cutoff_m}.")
        if not isinstance(self.replinear_rank, int) or self.replinear_rank < 0:
            raise ConfigError(
                f"`replinear_rank` must be an integer >= 0 (0 = no branches). Got replinear_rank={self.replinear_rank!r}."
            )
        if not isinstance(self.frame_cache_mb, int) or self.frame_cache_mb < 0:
            raise ConfigError(
                f"`frame_cache_mb` must be an integer >= 0 (0 = no decoded-frame cache). Got frame_cache_mb={self.frame_cache_mb!r}."
            )
        if self.cem_elites > self.cem_samples:
            raise ConfigError(
                f"`cem_elites` must not exceed `cem_samples`. Got cem_elites={self.cem_elites}, "
                f"cem_samples={self.cem_samples}."
            )
        if self.cem_receding_horizon > self.cem_horizon:
            raise ConfigError(
                f"`cem_receding_horizon` must not exceed `cem_horizon`. Got cem_receding_horizon="
                f"{self.cem_receding_horizon}, cem_horizon={self.cem_horizon}."
            )
        if not 0.0 <= self.scheduler_warmup_fraction < 1.0:
            raise ConfigError(
                f"`scheduler_warmup_fraction` must be in [0, 1). Got scheduler_warmup_fraction={self.scheduler_warmup_fraction}."
            )
        for name, allowed in (
            ("encoder_type", ENCODER_TYPES),
            ("aux_teacher", AUX_TEACHERS),
            ("depth_unit", DEPTH_UNITS),
            ("depth_polarity", DEPTH_POLARITIES),
            ("dtype", DTYPES),
            ("teacher_dtype", TEACHER_DTYPES),
            ("sigreg_scope", SIGREG_SCOPES),
            ("objective", OBJECTIVES),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"`{name}` must be one of {allowed}. Got {name}={getattr(self, name)!r}.")
        if self.objective == "motion" and self.depth_weight > 0:
            raise ConfigError(
                f"objective='motion' (the supervised ceiling) trains no teacher term; pass --policy.depth_weight=0. "
                f"Got depth_weight={self.depth_weight}."
            )
        if self.encoder_type == "dinov2" and not self.dinov2_path:
            raise ConfigError(
                "`encoder_type='dinov2'` needs `dinov2_path` (a local DINOv2 folder or a Hub id). Got dinov2_path=None."
            )
        if self.dtype == "auto":
            self.dtype = auto_dtype(self.device)  # recorded in config.json: a run says what it trained in

    # LeRobot hooks -------------------------------------------------------------------------------------
    # Clips are anchored at their LAST frame: a sample at dataset frame t is the clip t - N*f, ..., t - f, t
    # and the N*f actions t - N*f .. t - 1 between those frames (block i = actions t - N*f + i*f ..
    # t - N*f + i*f + f - 1, frame t - N*f + i*f -> t - N*f + (i+1)*f). Only past offsets are asked for, so
    # no loader ever reads past an episode's end (LeRobot's streaming reader clamps future video offsets to
    # one frame PAST the end, i.e. the next episode's first frame, without marking it as padding). Frames
    # before an episode's start come back with `*_is_pad` set and enter no loss.
    @property
    def observation_delta_indices(self) -> list[int]:
        """Frames -N*f, ..., -f, 0: N context frames and the frame they predict, ending at the sample."""
        N, f = self.history_size, self.frameskip
        return [(i - N) * f for i in range(N + 1)]

    @property
    def action_delta_indices(self) -> list[int]:
        """The N*f raw actions between those frames: -N*f, ..., -1."""
        return list(range(-self.history_size * self.frameskip, 0))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> LewmAdamWConfig:
        return LewmAdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> LewmCosineSchedulerConfig:
        return LewmCosineSchedulerConfig(warmup_fraction=self.scheduler_warmup_fraction)

    @property
    def needs_depth(self) -> bool:
        """Training reads the depth map only for the depth teacher with a non-zero weight."""
        return self.depth_weight > 0 and self.aux_teacher == "depth"

    # Features ------------------------------------------------------------------------------------------
    @property
    def action_dim(self) -> int:
        return self.action_feature.shape[0]

    @property
    def state_dim(self) -> int | None:
        feature = self.robot_state_feature
        return feature.shape[0] if (self.use_state and feature is not None) else None

    def validate_features(self) -> None:
        """Check the dataset features against this config (the policy calls it at construction)."""
        inputs = self.input_features or {}
        rgb = inputs.get(self.rgb_key)
        if rgb is None or rgb.type is not FeatureType.VISUAL:
            raise ConfigError(
                f"The policy reads RGB frames from `{self.rgb_key}`, which is not a visual input feature "
                f"(inputs: {sorted(inputs)}). Set --policy.rgb_key to the dataset's camera key."
            )
        expected = (3, self.image_size, self.image_size)
        if tuple(rgb.shape) != expected:
            raise ConfigError(
                f"`{self.rgb_key}` has shape {tuple(rgb.shape)} but the policy expects {expected} "
                f"(image_size={self.image_size}). Convert the dataset at {self.image_size} px or pass "
                f"--policy.image_size={rgb.shape[-1]} (a multiple of patch_size={self.patch_size}); "
                "frames are not resized."
            )
        if self.needs_depth:
            depth = inputs.get(self.depth_key)
            if depth is None:
                raise ConfigError(
                    f"depth_weight={self.depth_weight} needs the depth map `{self.depth_key}`, which the dataset "
                    f"does not have (inputs: {sorted(inputs)}). Pass --policy.depth_key=<key>, or "
                    "--policy.depth_weight=0 for the vanilla LeWM baseline."
                )
            if tuple(depth.shape[-2:]) != (self.image_size, self.image_size) or depth.shape[0] != 1:
                raise ConfigError(
                    f"`{self.depth_key}` has shape {tuple(depth.shape)}; expected a depth map (1, "
                    f"{self.image_size}, {self.image_size}). Convert the dataset with depth at the RGB size."
                )
        action = self.action_feature
        if action is None or len(action.shape) != 1:
            raise ConfigError(
                f"The policy needs a 1-D `{ACTION}` output feature; got {action}. The dataset must provide "
                "`action` (v_forward, v_left, yaw_rate)."
            )
        if self.use_state and self.robot_state_feature is None:
            raise ConfigError(
                f"use_state=True but the dataset has no `{OBS_STATE}`. Pass --policy.use_state=false."
            )
