"""Loading policies and datasets for evaluation, and the per-frame latent cache.

Sources are local folders or Hub repo ids (`NAME=PATH_OR_REPO[@REVISION]`). Every frame of a dataset is
decoded once (PyAV, one sequential decode per episode chunk) and encoded once per model, in batches, on
the GPU when present; image-space perturbations that must be re-encoded (surprise: brightness, colour
swap) are encoded in the same pass. Latents are cached on disk, keyed by a fingerprint of the model
weights, the dataset files and the image transform, so a second evaluation of the same pair is free.
Clips and windows are then assembled from the cache (eval/clips.py), never by re-decoding video.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from lerobot_depth_wm.common.errors import CheckpointError, ConfigError, DepthWMError
from lerobot_depth_wm.common.video_backend import DEFAULT_VIDEO_BACKEND, quiet_torchcodec_probe

RGB_KEY = "observation.images.rgb"
ACTION_KEY = "action"
DELTA_POSE_KEY = "delta_pose"
STATE_KEY = "observation.state"
DECODE_CHUNK = 256  # frames decoded per call (bounds memory for long episodes)
_REPO_ID = re.compile(r"^[\w.-]+/[\w.-]+$")


class EvalDataError(DepthWMError, ValueError):
    """A dataset or policy given to `depth-wm eval` cannot be used (missing key, wrong layout)."""


# ------------------------------------------------------------------------------------------------ sources
@dataclass(frozen=True)
class Source:
    """One `NAME=PATH_OR_REPO[@REVISION]` argument, resolved.

    Args:
        name: the column/row label used in the report.
        location: absolute local folder, or a Hub repo id.
        is_local: whether `location` is a folder on disk.
        revision: the Hub revision asked for (branch, tag or commit); None for local folders.
    """

    name: str
    location: str
    is_local: bool
    revision: str | None = None

    def describe(self) -> dict:
        return {"location": self.location, "local": self.is_local, "revision": self.revision}


def parse_source(spec: str, default_revision: str | None = None, what: str = "--policy") -> Source:
    """Parse `NAME=PATH_OR_REPO[@REVISION]`; a path that exists is local, anything else must be a repo id."""
    if "=" not in spec:
        raise ConfigError(f"{what} {spec!r}: expected NAME=PATH_OR_REPO (e.g. {what} vanilla=outputs/vanilla/export).")
    name, target = spec.split("=", 1)
    name = name.strip()
    if not name or not re.fullmatch(r"[\w.-]+", name):
        raise ConfigError(f"{what} {spec!r}: NAME must be letters, digits, '_', '-' or '.', got {name!r}.")
    path = Path(target).expanduser()
    if path.exists():
        return Source(name, str(path.resolve()), True, None)
    repo, _, revision = target.partition("@")
    if not _REPO_ID.match(repo):
        raise ConfigError(
            f"{what} {spec!r}: {target!r} is neither an existing folder nor a Hub repo id (owner/name[@revision])."
        )
    return Source(name, repo, False, revision or default_revision)


def _hub_commit(source: Source, repo_type: str) -> str | None:
    """The commit hash a Hub source resolves to (recorded in the report); None when offline."""
    if source.is_local:
        return None
    try:
        from huggingface_hub import HfApi

        info = HfApi().repo_info(source.location, repo_type=repo_type, revision=source.revision)
        return info.sha
    except Exception:  # offline or unauthorised: the requested revision is still recorded
        return None


# ------------------------------------------------------------------------------------------------ datasets
@dataclass
class EvalDataset:
    """A LeRobotDataset opened for evaluation plus its numeric columns in dataset order.

    Args:
        episode_index / frame_index: (n,) per frame; rows are sorted by episode, then frame.
        actions: (n, A) raw `action` (frame t -> t+1).
        delta_pose: (n, 6) or None when the dataset has no `delta_pose` (no VO probe then).
        state: (n, 7) odometry pose relative to the episode start, or None (no VO oracle row then).
    """

    source: Source
    dataset: object  # lerobot.datasets.lerobot_dataset.LeRobotDataset
    image_key: str
    episode_index: np.ndarray
    frame_index: np.ndarray
    actions: np.ndarray
    delta_pose: np.ndarray | None
    commit: str | None = None
    state: np.ndarray | None = None

    @property
    def name(self) -> str:
        return self.source.name

    @property
    def n_frames(self) -> int:
        return len(self.episode_index)

    def describe(self) -> dict:
        ds = self.dataset
        return {
            **self.source.describe(),
            "repo_id": ds.repo_id,
            "commit": self.commit,
            "codebase_version": ds.meta.info.get("codebase_version"),
            "fps": ds.fps,
            "n_frames": self.n_frames,
            "n_episodes": int(len(np.unique(self.episode_index))),
            "image_key": self.image_key,
            "image_shape": list(ds.meta.features[self.image_key]["shape"]),
        }

    def fingerprint(self) -> str:
        """Changes whenever the dataset's files change (metadata, data and video sizes/mtimes)."""
        root = Path(self.dataset.root)
        h = hashlib.sha256(f"{root.resolve()}|{self.source.revision}|{self.image_key}".encode())
        for path in sorted(root.rglob("*")):
            if path.is_file():
                st = path.stat()
                h.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}".encode())
        return h.hexdigest()[:16]

    def iter_frames(self, chunk: int = DECODE_CHUNK) -> Iterator[tuple[np.ndarray, torch.Tensor]]:
        """Yield (rows (k,), uint8 images (k, 3, H, W)) over the whole dataset, decoding each frame once."""
        from lerobot.datasets.video_utils import decode_video_frames

        ds = self.dataset
        timestamps = np.asarray(ds.hf_dataset.select_columns(["timestamp"]).with_format("numpy")[:]["timestamp"])
        is_video = self.image_key in ds.meta.video_keys
        from lerobot_depth_wm.eval.clips import episode_bounds

        for ep, (a, b) in episode_bounds(self.episode_index).items():
            for lo in range(a, b, chunk):
                rows = np.arange(lo, min(b, lo + chunk))
                if is_video:
                    meta = ds.meta.episodes[ep]
                    offset = meta[f"videos/{self.image_key}/from_timestamp"]
                    path = Path(ds.root) / ds.meta.get_video_file_path(ep, self.image_key)
                    try:
                        frames = decode_video_frames(
                            path, [offset + float(t) for t in timestamps[rows]], ds.tolerance_s,
                            DEFAULT_VIDEO_BACKEND, return_uint8=True,
                        )
                    except Exception as err:
                        raise EvalDataError(
                            f"Decoding {self.image_key} of episode {ep} (frames {rows[0] - a}..{rows[-1] - a}) from "
                            f"{path}: {err}. Re-convert the dataset or check the video file."
                        ) from err
                else:
                    frames = torch.stack([ds[int(r)][self.image_key] for r in rows])
                    frames = (frames * 255).round().to(torch.uint8) if frames.is_floating_point() else frames
                yield rows, frames


def load_dataset(source: Source, image_key: str = RGB_KEY, what: str | None = None) -> EvalDataset:
    """Open a LeRobotDataset (local folder or Hub repo id at its revision) and read its numeric columns.

    The files read (meta, data, the `image_key` video) are checked first against the converter's manifest,
    for finite numbers and, without a manifest, for decodable video (dataset_conversion/integrity.py).
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dataset_conversion.integrity import check_dataset

    quiet_torchcodec_probe()
    what = what or f"--dataset {source.name}"
    try:
        if source.is_local:
            info = Path(source.location) / "meta" / "info.json"
            if not info.is_file():
                raise EvalDataError(
                    f"--dataset {source.name}={source.location}: no meta/info.json; this is not a LeRobotDataset "
                    "folder. Convert your data with `depth-wm convert` first."
                )
            check_dataset(source.location, video_keys=[image_key], what=what)
            repo_id = json.loads(info.read_text()).get("repo_id") or f"local/{source.name}"
            ds = LeRobotDataset(repo_id, root=source.location, video_backend=DEFAULT_VIDEO_BACKEND)
        else:
            ds = LeRobotDataset(source.location, revision=source.revision, video_backend=DEFAULT_VIDEO_BACKEND)
            check_dataset(ds.root, video_keys=[image_key], what=what, hub=True)
    except DepthWMError:
        raise
    except Exception as err:
        where = source.location if source.is_local else f"{source.location}@{source.revision or 'main'}"
        raise EvalDataError(f"Opening dataset {source.name!r} ({where}): {err}") from err
    features = ds.meta.features
    for key in (image_key, ACTION_KEY):
        if key not in features:
            raise EvalDataError(
                f"Dataset {source.name!r} has no {key!r} feature (it has {sorted(features)}). The evaluation needs "
                f"the dataset contract of docs/architecture.md; pass --image-key for another camera key."
            )
    cols = ["episode_index", "frame_index", ACTION_KEY] + [k for k in (DELTA_POSE_KEY, STATE_KEY) if k in features]
    table = ds.hf_dataset.select_columns(cols).with_format("numpy")[:]
    episode_index = np.asarray(table["episode_index"], dtype=np.int64)
    frame_index = np.asarray(table["frame_index"], dtype=np.int64)
    order = np.lexsort((frame_index, episode_index))
    if not np.array_equal(order, np.arange(len(order))):
        raise EvalDataError(f"Dataset {source.name!r}: frames are not stored in episode/frame order.")
    return EvalDataset(
        source=source,
        dataset=ds,
        image_key=image_key,
        episode_index=episode_index,
        frame_index=frame_index,
        actions=np.asarray(table[ACTION_KEY], dtype=np.float32),
        delta_pose=np.asarray(table[DELTA_POSE_KEY], dtype=np.float32) if DELTA_POSE_KEY in table else None,
        commit=_hub_commit(source, "dataset"),
        state=np.asarray(table[STATE_KEY], dtype=np.float32) if STATE_KEY in table else None,
    )


# ------------------------------------------------------------------------------------------------ policies
class EvalModel:
    """A depth_lewm policy seen through the inference API of docs/architecture.md, for evaluation.

    Inputs and outputs are CPU float32 tensors; work happens on `device`. Actions are the dataset's raw
    `action` rows, normalised with the checkpoint's own saved preprocessor, and grouped into frameskip
    blocks with `policy.action_blocks`.
    """

    def __init__(self, source: Source, policy, normalizer, device: str, path: Path, commit: str | None = None):
        self.source = source
        self.policy = policy.to(device).eval()
        self.normalizer = normalizer
        self.device = device
        self.path = path
        self.commit = commit
        self.weights_id: str | None = None  # set for weights that exist only in memory (the untrained twin)
        cfg = policy.config
        self.history_size = int(cfg.history_size)
        self.frameskip = int(getattr(cfg, "frameskip", 1))
        size = cfg.image_size
        self.image_size = tuple(size) if isinstance(size, (list, tuple)) else (int(size), int(size))

    @property
    def name(self) -> str:
        return self.source.name

    def describe(self) -> dict:
        cfg = self.policy.config
        fields = ("encoder_type", "dinov2_path", "history_size", "frameskip", "image_size", "embed_dim", "depth_weight",
                  "aux_teacher", "replinear_rank", "objective", "dtype")  # dtype: what lerobot-train trained in
        return {
            **self.source.describe(),
            "path": str(self.path),
            "commit": self.commit,
            "config": {k: _jsonable(getattr(cfg, k)) for k in fields if hasattr(cfg, k)},
            "n_parameters": int(sum(p.numel() for p in self.policy.parameters())),
        }

    def fingerprint(self) -> str:
        if self.weights_id:
            return self.weights_id
        h = hashlib.sha256()
        for name in ("config.json", "model.safetensors"):
            p = self.path / name
            if p.is_file():
                with open(p, "rb") as fh:
                    for block in iter(lambda: fh.read(1 << 22), b""):
                        h.update(block)
        return h.hexdigest()[:16]

    def normalize_actions(self, actions: np.ndarray) -> np.ndarray:
        """(n, A) raw dataset actions -> (n, A) normalised as in training."""
        from lerobot.processor import TransitionKey, create_transition

        out = self.normalizer(create_transition(action=torch.as_tensor(actions, dtype=torch.float32)))
        return out[TransitionKey.ACTION].detach().cpu().float().numpy()

    def _model_input(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 or float [0, 1] -> float [0, 1] on the model's device, resized to image_size."""
        x = images.to(self.device)
        x = x.float() / 255.0 if not x.is_floating_point() else x.float()
        if tuple(x.shape[-2:]) != self.image_size:
            x = F.interpolate(x, size=self.image_size, mode="bilinear", antialias=True, align_corners=False)
        return x

    @torch.inference_mode()
    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 or float [0, 1] -> (B, D) latents (resized to image_size when needed)."""
        x = self._model_input(images)
        return self.policy.encode(x[:, None])[:, 0].float().cpu()  # (B, 1, 3, H, W) -> (B, D)

    def architecture(self) -> str:
        """What the untrained twin depends on: encoder type, input size and every parameter's name and shape
        (models that differ only in training settings or weights share it)."""
        shapes = sorted((k, tuple(v.shape)) for k, v in self.policy.state_dict().items())
        cfg = self.policy.config
        return json.dumps([cfg.encoder_type, list(self.image_size), shapes])

    def untrained(self, seed: int, name: str) -> "EvalModel":
        """The same architecture and config, randomly initialised with `seed` (the VO probe's untrained row)."""
        cfg = copy.deepcopy(self.policy.config)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            policy = type(self.policy)(cfg)
        twin = EvalModel(Source(name, self.source.location, self.source.is_local), policy, self.normalizer,
                         self.device, self.path)
        twin.weights_id = "untrained" + hashlib.sha256(f"{seed}|{self.architecture()}".encode()).hexdigest()[:16]
        return twin

    def backbone_view(self) -> "EvalModel":
        """This model with `encode` returning the encoder's output (a DINOv2 CLS token) before the projector."""
        view = copy.copy(self)
        view.source = Source(f"{self.name} (CLS)", self.source.location, self.source.is_local, self.source.revision)
        view.weights_id = self.fingerprint() + "-cls"
        view.encode = view._encode_backbone
        return view

    @torch.inference_mode()
    def _encode_backbone(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) uint8 or float [0, 1] -> (B, width) encoder outputs, before the projector."""
        x = self._model_input(images)
        return self.policy.model.encoder(x).float().cpu()

    @torch.inference_mode()
    def predict(self, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, N, D), (B, N f, A) normalised raw actions -> (B, N, D): position i predicts step i + 1."""
        blocks = self.policy.action_blocks(actions.to(self.device))
        return self.policy.predict(latents.to(self.device), blocks).float().cpu()

    @torch.inference_mode()
    def rollout(self, latents: torch.Tensor, actions: torch.Tensor, horizon: int) -> torch.Tensor:
        """(B, N, D), (B, (N + h - 1) f, A) -> (B, h, D), autoregressive over the ground-truth actions."""
        blocks = self.policy.action_blocks(actions.to(self.device))
        return self.policy.rollout(latents.to(self.device), blocks, horizon).float().cpu()


def _jsonable(v):
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return str(v)


def default_device() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


def load_policy(source: Source, device: str | None = None) -> EvalModel:
    """Load a depth_lewm pretrained folder (local, or downloaded from the Hub at its revision)."""
    from lerobot.processor import NormalizerProcessorStep, PolicyProcessorPipeline

    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy  # registers the policy and its processor step

    if source.is_local:
        path = Path(source.location)
    else:  # safe download: safetensors/JSON/Markdown only, merged weights, strict load check
        from lerobot_depth_wm.hub.push_pull import pull_pretrained

        path = pull_pretrained(source.location, revision=source.revision)
    if (path / "pretrained_model" / "config.json").is_file():
        path = path / "pretrained_model"  # a lerobot-train checkpoint step folder
    missing = [n for n in ("config.json", "model.safetensors", "policy_preprocessor.json") if not (path / n).is_file()]
    if missing:
        raise CheckpointError(
            f"--policy {source.name}={source.location}: {path} lacks {missing}. Pass a pretrained folder written "
            "by lerobot-train (checkpoints/<step>/pretrained_model) or `depth-wm export`."
        )
    try:
        policy = DepthLewmPolicy.from_pretrained(str(path))
        pipeline = PolicyProcessorPipeline.from_pretrained(str(path), config_filename="policy_preprocessor.json")
    except DepthWMError:
        raise
    except Exception as err:
        raise CheckpointError(f"Loading policy {source.name!r} from {path}: {err}") from err
    normalizers = [s for s in pipeline.steps if isinstance(s, NormalizerProcessorStep)]
    if not normalizers:
        raise CheckpointError(
            f"Policy {source.name!r}: {path / 'policy_preprocessor.json'} has no normalizer step, so dataset actions "
            "cannot be normalised as in training. Re-export the policy with its processors."
        )
    return EvalModel(source, policy, normalizers[0], device or default_device(), path, _hub_commit(source, "model"))


# ------------------------------------------------------------------------------------------------ encoding
@dataclass
class EncodedDataset:
    """Everything the metrics need for one (model, dataset) pair, in dataset row order.

    Args:
        latents: {"rgb": (n, D), <image perturbation>: (n, D)} float32.
        actions: (n, A) normalised with the model's preprocessor.
    """

    name: str
    latents: dict[str, np.ndarray]
    actions: np.ndarray
    episode_index: np.ndarray
    delta_pose: np.ndarray | None = None
    info: dict = field(default_factory=dict)


class LatentCache:
    """Per-frame latents on disk: `<dir>/<model fp>-<dataset fp>-<variant>.npy`, written atomically."""

    def __init__(self, directory: Path | None):
        self.directory = Path(directory) if directory else None
        self._memory: dict[str, np.ndarray] = {}

    def _path(self, key: str) -> Path | None:
        return self.directory / f"{key}.npy" if self.directory else None

    def get(self, key: str) -> np.ndarray | None:
        if key in self._memory:
            return self._memory[key]
        path = self._path(key)
        if path is not None and path.is_file():
            self._memory[key] = np.load(path)
            return self._memory[key]
        return None

    def put(self, key: str, value: np.ndarray) -> None:
        self._memory[key] = value
        path = self._path(key)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp{os.getpid()}.npy")
            try:
                np.save(tmp, value)
                os.replace(tmp, path)
            except BaseException:
                tmp.unlink(missing_ok=True)  # a full disk or a signal leaves no half-written file
                raise


def encode_dataset(
    model: EvalModel,
    data: EvalDataset,
    cache: LatentCache,
    variants: dict[str, tuple[str, Callable[[torch.Tensor], torch.Tensor] | None]] | None = None,
    batch_size: int = 64,
) -> EncodedDataset:
    """Encode every frame once per variant (decoding each frame once for all variants together).

    Args:
        variants: {name: (cache id, transform of float images (B, 3, H, W) in [0, 1] or None)}; "rgb"
            (the untouched frames) is always included. The cache id must change with the transform's
            strength (e.g. "brightness_0.3").
    """
    variants = {"rgb": ("rgb", None), **(variants or {})}
    base = f"{model.fingerprint()}-{data.fingerprint()}"
    latents = {name: cache.get(f"{base}-{cid}") for name, (cid, _) in variants.items()}
    todo = [name for name, z in latents.items() if z is None or len(z) != data.n_frames]
    if todo:
        out = {name: [] for name in todo}
        bar = tqdm(total=data.n_frames, desc=f"encode {model.name} on {data.name} ({', '.join(todo)})", unit="frame")
        for _, frames in data.iter_frames():
            for lo in range(0, len(frames), batch_size):
                x = frames[lo : lo + batch_size].float() / 255.0  # (b, 3, H, W) in [0, 1]
                for name in todo:
                    transform = variants[name][1]
                    out[name].append(model.encode(transform(x) if transform else x).numpy())
            bar.update(len(frames))
        bar.close()
        for name in todo:
            latents[name] = np.concatenate(out[name]).astype(np.float32)
            cache.put(f"{base}-{variants[name][0]}", latents[name])
    return EncodedDataset(
        name=data.name,
        latents=latents,
        actions=model.normalize_actions(data.actions),
        episode_index=data.episode_index,
        delta_pose=data.delta_pose,
    )
