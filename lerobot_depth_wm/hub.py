"""Hub round trip: `depth-wm push|pull`, merged-only uploads, safe downloads, dataset pushes.

What goes to the Hub is always the deployable model: RepLinear branches folded into the base weights
(`export.merge_policy`), `config.json` with `replinear_rank = 0`, `model.safetensors` without branch
tensors, the pre/post processors, `train_config.json`, and a model card (README.md, YAML metadata:
library_name lerobot, tags, datasets, evaluation results). Both ways of pushing produce these same files:

    depth-wm push CHECKPOINT_OR_EXPORT OWNER/NAME          (after training, from any checkpoint or export)
    lerobot-train ... --policy.repo_id=OWNER/NAME          (LeRobot's end-of-training push: the policy's
                                                            `push_model_to_hub` delegates here, LeRobot then
                                                            pushes the processors itself)

Downloads never fetch pickled files (`*.bin`, `*.pt`, ...): only safetensors, JSON and Markdown, and the
download is checked (policy type, no branch tensors, strict load) before it is handed back.

Network failures, offline mode and authorisation problems become `HubError`s that say what to do; a
failed push leaves the local files untouched (everything is staged in a temporary folder).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import re
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lerobot_depth_wm.errors import CheckpointError, ConfigError, HubError

if TYPE_CHECKING:
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

logger = logging.getLogger(__name__)

POLICY_TYPE = "depth_lewm"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TRAIN_CONFIG_FILE = "train_config.json"
CARD_FILE = "README.md"
PROCESSOR_PREFIXES = ("policy_preprocessor", "policy_postprocessor")
# What a model repo may contain, for upload and for download (LeRobot's own push uses the same list plus
# *.yaml). Pickled weights are never fetched: unpickling runs arbitrary code.
ALLOWED_PATTERNS = ["*.safetensors", "*.json", "*.md"]
PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".ckpt", ".pkl", ".pickle")
CARD_TAGS = ["robotics", "lerobot", POLICY_TYPE, "world-model", "jepa", "depth-regularization"]
BRANCH_SUFFIXES = (".branch_a", ".branch_b")  # RepLinear's training-only tensors (model/replinear.py)


# ------------------------------------------------------------------------------------------------ errors
def _endpoint() -> str:
    from huggingface_hub import constants

    return constants.ENDPOINT


def check_repo_id(repo_id: str) -> str:
    """`OWNER/NAME` with the Hub's character rules, or a ConfigError naming the problem."""
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    try:
        validate_repo_id(repo_id)
    except HFValidationError as err:
        raise ConfigError(f"Invalid Hub repo id {repo_id!r}: {err}") from err
    if repo_id.count("/") != 1:
        raise ConfigError(f"Hub repo id {repo_id!r} must be OWNER/NAME (your user or organisation, then a name).")
    return repo_id


@contextlib.contextmanager
def hub_errors(action: str, repo_id: str, *, local_note: str = "") -> Iterator[None]:
    """Turn huggingface_hub / network exceptions into a HubError that says what failed and what to do."""
    import httpx
    from huggingface_hub.errors import (
        EntryNotFoundError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    where = f"{action} {repo_id!r} on {_endpoint()}"
    note = f" {local_note}" if local_note else ""
    try:
        yield
    except OfflineModeIsEnabled as err:
        raise HubError(
            f"{where}: offline mode is on (HF_HUB_OFFLINE=1). Set HF_HUB_OFFLINE=0 (or unset it) and retry.{note}"
        ) from err
    except (httpx.ConnectError, httpx.TimeoutException, httpx.NetworkError) as err:
        raise HubError(
            f"{where}: cannot reach the Hub ({err}). Check your network connection and HF_ENDPOINT, then retry.{note}"
        ) from err
    except RevisionNotFoundError as err:
        raise HubError(f"{where}: revision not found. List branches and tags with `hf repos branch list`.{note}") from err
    except RepositoryNotFoundError as err:
        raise HubError(
            f"{where}: repository not found (or private and you are not logged in). Check the id, or run "
            f"`hf auth login` with a token that can read it.{note}"
        ) from err
    except EntryNotFoundError as err:
        raise HubError(f"{where}: a file is missing in the repository ({err}).{note}") from err
    except LocalEntryNotFoundError as err:
        raise HubError(f"{where}: not in the local cache and the Hub cannot be reached ({err}).{note}") from err
    except HfHubHTTPError as err:
        status = err.response.status_code if err.response is not None else None
        if status in (401, 403):
            raise HubError(
                f"{where}: not authorised (HTTP {status}). Run `hf auth login` with a write token for this "
                f"namespace.{note}"
            ) from err
        raise HubError(f"{where}: the Hub answered HTTP {status}: {err}.{note}") from err


# ------------------------------------------------------------------------------------------------ local folders
def find_pretrained_dir(path: str | Path) -> Path:
    """The pretrained folder inside an export, a checkpoint step folder or a lerobot-train output folder."""
    path = Path(path).expanduser()
    candidates = [path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"]
    for candidate in candidates:
        if (candidate / CONFIG_FILE).is_file() and (candidate / WEIGHTS_FILE).is_file():
            return candidate
    if not path.exists():
        raise CheckpointError(f"{path} does not exist. Pass a `depth-wm export` folder or a lerobot-train checkpoint.")
    pickled = sorted(p.name for p in path.iterdir() if p.suffix in PICKLE_SUFFIXES) if path.is_dir() else []
    hint = f" It holds pickled weights {pickled}, which depth-wm never loads (unsafe)." if pickled else ""
    raise CheckpointError(
        f"{path} is not a pretrained folder: none of {[str(c) for c in candidates]} has both {CONFIG_FILE} and "
        f"{WEIGHTS_FILE}.{hint} Pass a `depth-wm export` folder, a checkpoint (<output_dir>/checkpoints/<step>) "
        "or a lerobot-train output folder."
    )


def check_pretrained_files(folder: Path, *, merged: bool) -> dict:
    """Check a pretrained folder before loading it: our policy type, safetensors weights, (no) branches.

    Returns the parsed config.json. Raises CheckpointError naming the file, the key and the fix.
    """
    from safetensors import safe_open

    config_path, weights_path = folder / CONFIG_FILE, folder / WEIGHTS_FILE
    if not config_path.is_file():
        raise CheckpointError(f"{folder} has no {CONFIG_FILE}: not a LeRobot pretrained folder.")
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{config_path} is not valid JSON ({err}).") from err
    if config.get("type") != POLICY_TYPE:
        raise CheckpointError(
            f"{config_path}: policy type is {config.get('type')!r}, expected {POLICY_TYPE!r}. This is a checkpoint "
            "of another LeRobot policy; load it with that policy's class (lerobot.policies.factory)."
        )
    if not weights_path.is_file():
        pickled = sorted(p.name for p in folder.iterdir() if p.suffix in PICKLE_SUFFIXES)
        hint = f" Found pickled weights {pickled}: they are never loaded (unsafe); re-save as safetensors." if pickled else ""
        raise CheckpointError(f"{folder} has no {WEIGHTS_FILE}.{hint}")
    try:
        with safe_open(str(weights_path), framework="pt") as f:
            keys = list(f.keys())
    except Exception as err:  # safetensors raises its own error types for corrupt headers
        raise CheckpointError(f"{weights_path} is not a readable safetensors file ({err}).") from err
    branch_keys = [k for k in keys if k.endswith(BRANCH_SUFFIXES)]
    if merged and (branch_keys or config.get("replinear_rank", 0) != 0):
        example = branch_keys[0] if branch_keys else f"replinear_rank={config.get('replinear_rank')}"
        raise CheckpointError(
            f"{folder} holds RepLinear training branches ({len(branch_keys)} tensors, e.g. {example!r}) where a "
            "merged model is expected. Merge them first: `depth-wm export CHECKPOINT OUT` (or push the checkpoint "
            "with `depth-wm push`, which merges on the fly)."
        )
    return config


# ------------------------------------------------------------------------------------------------ model card
def _flatten_numbers(tree: Any, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], float]]:
    """(key path, value) for every finite number in a nested JSON object (lists indexed by position)."""
    if isinstance(tree, bool):
        return
    if isinstance(tree, (int, float)):
        if math.isfinite(tree):
            yield prefix, float(tree)
    elif isinstance(tree, dict):
        for key, value in tree.items():
            yield from _flatten_numbers(value, (*prefix, str(key)))
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            yield from _flatten_numbers(value, (*prefix, str(i)))


def load_results(path: str | Path | None) -> dict | None:
    """Read an evaluation results.json (any nesting; every numeric leaf becomes one card entry)."""
    if path is None:
        return None
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--results {path}: file not found. Pass the results.json written by `depth-wm eval`.")
    try:
        results = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"--results {path}: not valid JSON ({err}).") from err
    if not isinstance(results, dict) or not any(True for _ in _flatten_numbers(results)):
        raise ConfigError(f"--results {path}: expected a JSON object with numeric results, found none.")
    return results


@dataclass(frozen=True)
class CardMetric:
    """One evaluation number for the model card: `metric` on `dataset` (a Hub id in `dataset_id` if known)."""

    dataset: str
    metric: str
    value: float
    ci: tuple[float, float] | None = None
    dataset_id: str | None = None


def _slug(text: str) -> str:
    """'Rollout goal sim. (h=2)' -> 'rollout_goal_sim_h_2' (a model-index metric type)."""
    return re.sub(r"[^0-9a-z]+", "_", text.lower()).strip("_")


def card_metrics(
    results: dict, *, model: str | None = None, model_dir: Path | None = None
) -> tuple[list[CardMetric], str | None]:
    """The numbers of ONE model from a results.json, and that model's name in it.

    `depth-wm eval` results (keys settings/models/datasets/metrics) give the Table-1 rows of the chosen
    column: `model`, else the only model, else the model evaluated from `model_dir`. Any other JSON
    object gives every numeric leaf (dataset = first key).
    """
    if not {"models", "datasets", "metrics"} <= set(results):
        return [
            CardMetric(path[0] if len(path) > 1 else "eval", "/".join(path[1:]) if len(path) > 1 else path[0], value)
            for path, value in _flatten_numbers(results)
        ], None
    from lerobot_depth_wm.eval.report import table_rows

    names = list(results["models"])
    if model is None and len(names) == 1:
        model = names[0]
    elif model is None and model_dir is not None:
        here = model_dir.resolve()
        matches = [
            m for m, info in results["models"].items()
            if here in {Path(info.get(k) or "/nonexistent").resolve() for k in ("path", "location")}
        ]
        model = matches[0] if len(matches) == 1 else None
    if model not in results["models"]:
        raise ConfigError(
            f"results.json holds models {names}; choose the column of this policy with --results-model NAME."
        )
    hub_ids = {d: info["location"] for d, info in results["datasets"].items() if info.get("local") is False}
    metrics = []
    for row in table_rows(results):
        cell = row.cells.get(model)
        value = cell.get("value") if isinstance(cell, dict) else cell
        if value is None or not math.isfinite(float(value)):
            continue
        label, _, dataset = row.label.partition(" — ")
        ci = (cell["ci_low"], cell["ci_high"]) if isinstance(cell, dict) and cell.get("n_groups", 0) >= 2 else None
        metrics.append(CardMetric(dataset or "all", label, float(value), ci, hub_ids.get(dataset)))
    return metrics, model


def build_model_card(
    repo_id: str,
    config: dict,
    train_config: dict | None = None,
    metrics: list[CardMetric] | None = None,
    n_parameters: int | None = None,
) -> str:
    """README.md text: YAML metadata (library lerobot, tags, datasets, model-index) and a short description."""
    from huggingface_hub import EvalResult, ModelCardData

    metrics = metrics or []
    dataset_ids = []
    dataset_cfg = (train_config or {}).get("dataset") or {}
    repo = dataset_cfg.get("repo_id")
    for rid in [*(repo if isinstance(repo, list) else [repo]), *(m.dataset_id for m in metrics)]:
        if rid and rid not in dataset_ids:
            dataset_ids.append(rid)

    eval_results = [
        EvalResult(
            task_type="robotics",
            task_name="World-model evaluation (depth-wm eval)",
            dataset_type=m.dataset_id or m.dataset,
            dataset_name=m.dataset,
            metric_type=_slug(m.metric),
            metric_name=m.metric,
            metric_value=m.value,
        )
        for m in metrics
    ]
    tags = list(dict.fromkeys([*CARD_TAGS, *(config.get("tags") or [])]))
    card_data = ModelCardData(
        library_name="lerobot",
        pipeline_tag="robotics",
        license=config.get("license") or "apache-2.0",
        tags=tags,
        datasets=dataset_ids or None,
        model_name=repo_id.split("/")[-1],
        eval_results=eval_results or None,
    )

    depth = config.get("depth_weight", 0)
    train_policy = (train_config or {}).get("policy") or {}
    lines = [
        "---",
        card_data.to_yaml(),
        "---",
        "",
        f"# {repo_id}",
        "",
        "A LeWM-style JEPA world model (ViT encoder -> projector latent, AdaLN-zero causal predictor over "
        "actions) trained with the `depth_lewm` LeRobot plugin (lerobot-depth-wm). "
        + (
            f"Depth was used during training only, as a geometric teacher (weight {depth}); inference is RGB-only."
            if depth and config.get("aux_teacher", "depth") == "depth"
            else f"Trained with the frame's {config['aux_teacher']} view as a non-geometric teacher (weight {depth})."
            if depth
            else "Trained without depth regularisation (vanilla LeWM)."
        ),
        "",
        "These weights are merged: the training-only RepLinear branches"
        + (f" (rank {train_policy['replinear_rank']} during training)" if "replinear_rank" in train_policy else "")
        + " are folded into the base linears, so the model has the vanilla architecture (`replinear_rank = 0`)"
        + (f", {n_parameters:,} parameters." if n_parameters else "."),
        "",
        "## Use",
        "",
        "```python",
        "from lerobot_depth_wm import DepthLewmPolicy  # also registers the depth_lewm policy type",
        "",
        f'policy = DepthLewmPolicy.from_pretrained("{repo_id}")',
        "latents = policy.encode(images)  # (B, T, 3, H, W) float RGB in [0, 1] -> (B, T, D)",
        "```",
        "",
        f"Command line: `depth-wm pull {repo_id}`, `depth-wm eval --policy NAME={repo_id} --dataset ...`.",
        "",
        "## Model",
        "",
        "| setting | value |",
        "|---|---|",
        f"| image size / patch | {config.get('image_size')} / {config.get('patch_size')} |",
        f"| latent dim | {config.get('embed_dim')} |",
        f"| predictor depth / history | {config.get('predictor_depth')} / {config.get('history_size')} |",
        f"| frameskip | {config.get('frameskip')} |",
        f"| depth weight (training) | {depth} |",
    ]
    if train_config:
        lines += [
            "",
            "## Training",
            "",
            "| setting | value |",
            "|---|---|",
            f"| dataset | {', '.join(dataset_ids) or 'n/a'} |",
            f"| steps | {train_config.get('steps')} |",
            f"| batch size | {train_config.get('batch_size')} |",
            f"| seed | {train_config.get('seed')} |",
        ]
    if metrics:
        lines += ["", "## Evaluation (`depth-wm eval`)", "", "| dataset | metric | value | 95% interval |", "|---|---|---|---|"]
        lines += [
            f"| {m.dataset} | {m.metric} | {m.value:.4g} | {f'[{m.ci[0]:.4g}, {m.ci[1]:.4g}]' if m.ci else '–'} |"
            for m in metrics
        ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ staging
def _merged_copy(policy: DepthLewmPolicy) -> DepthLewmPolicy:
    from lerobot_depth_wm.export import merge_policy

    merged = merge_policy(policy)
    branch_keys = [k for k in merged.state_dict() if k.endswith(BRANCH_SUFFIXES)]
    if branch_keys or getattr(merged.config, "replinear_rank", 0) != 0:
        raise CheckpointError(
            f"merge_policy left RepLinear branches ({branch_keys[:3]}, replinear_rank="
            f"{merged.config.replinear_rank}); refusing to upload unmerged weights."
        )
    return merged


def stage_policy(
    policy: DepthLewmPolicy,
    out_dir: Path,
    *,
    repo_id: str,
    train_config: TrainPipelineConfig | Path | None = None,
    processors_from: Path | None = None,
    metrics: list[CardMetric] | None = None,
    saved_device: str | None = None,
) -> Path:
    """Write the repo contents for `policy` into `out_dir`: merged weights, config, train config, card.

    `processors_from` copies the saved pre/post processor files of a checkpoint; `train_config` is a
    TrainPipelineConfig (end of training) or the path of a saved train_config.json (checkpoint);
    `saved_device` is the `device` to write into config.json (the checkpoint's, when it was loaded on
    another device for merging).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    merged = _merged_copy(policy)
    if saved_device is not None:
        merged.config.device = saved_device
    merged.save_pretrained(out_dir)  # config.json (replinear_rank 0) + model.safetensors
    check_pretrained_files(out_dir, merged=True)

    if processors_from is not None:
        for path in sorted(processors_from.iterdir()):
            if path.is_file() and path.name.startswith(PROCESSOR_PREFIXES) and path.suffix in (".json", ".safetensors"):
                shutil.copy2(path, out_dir / path.name)
    if isinstance(train_config, Path):
        if train_config.is_file():
            shutil.copy2(train_config, out_dir / TRAIN_CONFIG_FILE)
    elif train_config is not None:
        train_config.save_pretrained(out_dir)  # writes train_config.json

    train_dict = json.loads((out_dir / TRAIN_CONFIG_FILE).read_text()) if (out_dir / TRAIN_CONFIG_FILE).is_file() else None
    config = json.loads((out_dir / CONFIG_FILE).read_text())
    n_parameters = sum(p.numel() for p in merged.parameters())
    card = build_model_card(repo_id, config, train_dict, metrics, n_parameters)
    (out_dir / CARD_FILE).write_text(card)
    return out_dir


def stage_checkpoint(
    source: str | Path, out_dir: Path, *, repo_id: str, results: dict | None = None, results_model: str | None = None
) -> Path:
    """Load a checkpoint or export strictly, merge it, and stage its repo contents in `out_dir`."""
    from lerobot_depth_wm import DepthLewmPolicy  # registers the policy type and its processor step

    from lerobot.configs.policies import PreTrainedConfig

    folder = find_pretrained_dir(source)
    raw_config = check_pretrained_files(folder, merged=False)
    metrics = card_metrics(results, model=results_model, model_dir=folder)[0] if results else None
    config = PreTrainedConfig.from_pretrained(str(folder))
    config.device = "cpu"  # merge on the CPU whatever trained it; config.json keeps the checkpoint's device
    policy = DepthLewmPolicy.from_pretrained(str(folder), config=config)
    return stage_policy(
        policy,
        out_dir,
        repo_id=repo_id,
        train_config=folder / TRAIN_CONFIG_FILE,
        processors_from=folder,
        metrics=metrics,
        saved_device=raw_config.get("device"),
    )


# ------------------------------------------------------------------------------------------------ upload
def _upload(folder: Path, repo_id: str, *, private: bool | None, revision: str | None, message: str, note: str):
    """Create the repo (and branch) if needed and upload `folder` as one commit. Returns the CommitInfo."""
    from huggingface_hub import HfApi

    api = HfApi()
    with hub_errors("Uploading to", repo_id, local_note=note):
        api.create_repo(repo_id=repo_id, private=private, exist_ok=True)
        if revision and revision != "main":
            api.create_branch(repo_id=repo_id, branch=revision, exist_ok=True)
        return api.upload_folder(
            repo_id=repo_id,
            repo_type="model",
            folder_path=folder,
            revision=revision,
            commit_message=message,
            allow_patterns=ALLOWED_PATTERNS,
        )


def _fail_fast_if_offline(repo_id: str, note: str) -> None:
    from huggingface_hub import constants

    if constants.is_offline_mode():
        raise HubError(
            f"Uploading to {repo_id!r}: offline mode is on (HF_HUB_OFFLINE=1). Set HF_HUB_OFFLINE=0 (or unset it) "
            f"and retry.{note}"
        )


def push_pretrained(
    source: str | Path,
    repo_id: str,
    *,
    private: bool = False,
    revision: str | None = None,
    results: str | Path | None = None,
    results_model: str | None = None,
) -> str:
    """Push a checkpoint or export (merged on the fly) to `repo_id`; returns the commit URL.

    Args:
        source: `depth-wm export` folder, checkpoint step folder, or lerobot-train output folder.
        repo_id: OWNER/NAME; created if missing (private when `private`).
        revision: branch to commit to (created from main if missing); default main.
        results: optional results.json from `depth-wm eval`, written into the model card.
        results_model: the column of `results` that is this policy (needed only when it holds several
            models and none was evaluated from `source`).
    """
    check_repo_id(repo_id)
    results_dict = load_results(results)
    folder = find_pretrained_dir(source)
    check_pretrained_files(folder, merged=False)  # local problems first, before any request
    if results_dict:
        card_metrics(results_dict, model=results_model, model_dir=folder)
    note = f"Nothing was uploaded; {source} is unchanged."
    _fail_fast_if_offline(repo_id, note)
    with tempfile.TemporaryDirectory(prefix="depth-wm-push-") as tmp:
        staged = stage_checkpoint(
            source, Path(tmp) / "repo", repo_id=repo_id, results=results_dict, results_model=results_model
        )
        info = _upload(staged, repo_id, private=private, revision=revision, message="Upload merged depth_lewm policy", note=note)
    return info.commit_url


def push_policy_from_training(
    policy: DepthLewmPolicy,
    cfg: TrainPipelineConfig,
    peft_model=None,
    state_dict: dict | None = None,
    dataset_meta=None,
) -> str:
    """End-of-training push (LeRobot's `PreTrainedPolicy.push_model_to_hub` signature): merged weights only.

    Uploads config.json (replinear_rank 0), model.safetensors (merged), train_config.json and README.md to
    `policy.config.repo_id`; lerobot-train pushes the processors right after. `state_dict` (FSDP: gathered
    on the main process) replaces the live weights; `dataset_meta` is accepted for signature compatibility
    (the card is built from the train config so both push paths write the same README).
    """
    del dataset_meta
    if peft_model is not None:
        raise ConfigError("depth_lewm does not support PEFT training (--peft.*); train without it.")
    repo_id = check_repo_id(policy.config.repo_id or "")
    note = "The training checkpoints in the output folder are unchanged; push one later with `depth-wm push`."
    _fail_fast_if_offline(repo_id, note)
    if state_dict is not None:
        from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

        gathered = DepthLewmPolicy(policy.config)
        gathered.load_state_dict(state_dict, strict=True)
        policy = gathered
    with tempfile.TemporaryDirectory(prefix="depth-wm-push-") as tmp:
        staged = stage_policy(policy, Path(tmp) / "repo", repo_id=repo_id, train_config=cfg)
        info = _upload(
            staged, repo_id, private=policy.config.private, revision=None,
            message="Upload merged depth_lewm policy (end of training)", note=note,
        )
    logger.info(f"Model pushed to {info.repo_url.url}")  # lerobot.jobs watches for this exact line
    return info.commit_url


# ------------------------------------------------------------------------------------------------ download
def pull_pretrained(repo_id: str, *, revision: str | None = None, out_dir: str | Path | None = None) -> Path:
    """Download a merged depth_lewm policy (safetensors/JSON/Markdown only) and check it loads strictly.

    Returns the local folder: `out_dir` when given, else the snapshot in the Hub cache.
    """
    from huggingface_hub import HfApi, snapshot_download

    check_repo_id(repo_id)
    with hub_errors("Downloading", repo_id):
        info = HfApi().model_info(repo_id, revision=revision)
        files = {s.rfilename for s in info.siblings or []}
        if WEIGHTS_FILE not in files or CONFIG_FILE not in files:
            pickled = sorted(f for f in files if f.endswith(PICKLE_SUFFIXES))
            hint = (
                f" It holds pickled weights {pickled}: depth-wm never loads pickles (they can run code); "
                "ask the author for a safetensors export."
                if pickled
                else ""
            )
            raise CheckpointError(
                f"{repo_id}@{revision or 'main'} is not a pretrained policy: it lacks "
                f"{sorted({WEIGHTS_FILE, CONFIG_FILE} - files)}.{hint}"
            )
        path = snapshot_download(
            repo_id,
            revision=info.sha,  # pin the commit seen above
            allow_patterns=ALLOWED_PATTERNS,
            local_dir=str(out_dir) if out_dir is not None else None,
        )
    folder = Path(path)
    check_pretrained_files(folder, merged=True)
    from lerobot_depth_wm import DepthLewmPolicy

    DepthLewmPolicy.from_pretrained(str(folder))  # strict: raises CheckpointError on any mismatch
    return folder


# ------------------------------------------------------------------------------------------------ datasets
@contextlib.contextmanager
def _card_validation_on_configured_endpoint() -> Iterator[None]:
    """huggingface_hub's `RepoCard.validate` posts to https://huggingface.co whatever HF_ENDPOINT says.

    LeRobotDataset.push_to_hub calls it, so pushing to a self-hosted Hub from a machine without internet
    fails after the data upload. Within this context the check goes to the configured endpoint instead.
    """
    from huggingface_hub import RepoCard, constants
    from huggingface_hub.utils import get_session, hf_raise_for_status

    if constants.ENDPOINT.rstrip("/") == "https://huggingface.co":
        yield
        return
    original = RepoCard.validate

    def validate(self, repo_type: str | None = None) -> None:
        body = {"repoType": repo_type or self.repo_type, "content": str(self)}
        response = get_session().post(f"{constants.ENDPOINT}/api/validate-yaml", json=body)
        if response.status_code == 400:
            raise ValueError(response.text)
        hf_raise_for_status(response)

    RepoCard.validate = validate
    try:
        yield
    finally:
        RepoCard.validate = original


def push_dataset(
    dataset: LeRobotDataset | str | Path,
    repo_id: str | None = None,
    *,
    private: bool = False,
    branch: str | None = None,
    tags: list[str] | None = None,
    push_videos: bool = True,
) -> str:
    """Push a LeRobotDataset (an open one, or a local dataset folder) with LeRobot's own `push_to_hub`.

    A folder needs `repo_id` (LeRobot does not store the repo id inside the dataset). Creates the dataset
    repo if missing, uploads data, videos and meta, writes the dataset card and tags the codebase version
    (v3.0) that `LeRobotDataset(repo_id)` resolves. Returns the dataset repo id.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if not isinstance(dataset, LeRobotDataset):
        if repo_id is None:
            raise ConfigError(f"Pushing dataset folder {dataset}: give the Hub repo id (OWNER/NAME) to push it to.")
        check_repo_id(repo_id)
        root = Path(dataset)
        if not (root / "meta" / "info.json").is_file():
            raise ConfigError(f"{root} is not a LeRobotDataset folder (no meta/info.json).")
        dataset = LeRobotDataset(repo_id, root=root)
    elif repo_id is not None and repo_id != dataset.repo_id:
        raise ConfigError(f"Dataset was opened as {dataset.repo_id!r} but repo_id={repo_id!r} was given.")
    repo_id = check_repo_id(dataset.repo_id)
    note = f"The local dataset in {dataset.root} is unchanged."
    _fail_fast_if_offline(repo_id, note)
    with hub_errors("Uploading dataset to", repo_id, local_note=note), _card_validation_on_configured_endpoint():
        dataset.push_to_hub(
            branch=branch,
            tags=list(dict.fromkeys(["depth-wm", *(tags or [])])),
            private=private,
            push_videos=push_videos,
        )
    return repo_id


# ------------------------------------------------------------------------------------------------ CLI
def configure_push_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Upload a depth_lewm policy to the Hugging Face Hub as a merged model (RepLinear branches folded in, "
        "never branch weights): config.json, model.safetensors, processors, train_config.json and a model card. "
        "Uses HF_ENDPOINT and your `hf auth login` token."
    )
    parser.add_argument(
        "source",
        metavar="CHECKPOINT_OR_EXPORT",
        help="a `depth-wm export` folder, a lerobot-train checkpoint (<output_dir>/checkpoints/<step>) or a "
        "lerobot-train output folder (its last checkpoint is used); checkpoints are merged on the fly",
    )
    parser.add_argument("repo_id", metavar="REPO_ID", help="target model repo, OWNER/NAME (created if missing)")
    parser.add_argument("--private", action="store_true", help="create the repo as private (if it does not exist)")
    parser.add_argument("--revision", default=None, help="branch to commit to, created from main if missing (default: main)")
    parser.add_argument(
        "--results", default=None, metavar="RESULTS_JSON",
        help="results.json written by `depth-wm eval`; this policy's numbers go into the model card (YAML "
        "model-index + table)",
    )
    parser.add_argument(
        "--results-model", default=None, metavar="NAME",
        help="the --policy NAME of this policy in RESULTS_JSON; needed only when it holds several models and none "
        "was evaluated from CHECKPOINT_OR_EXPORT",
    )


def run_push(args: argparse.Namespace) -> int:
    url = push_pretrained(
        args.source, args.repo_id, private=args.private, revision=args.revision,
        results=args.results, results_model=args.results_model,
    )
    print(f"Pushed merged policy to {args.repo_id}: {url}")
    return 0


def configure_pull_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Download a depth_lewm policy from the Hugging Face Hub (safetensors, JSON and the model card only: "
        "pickled files are never fetched) and check it loads strictly. Prints the local folder."
    )
    parser.add_argument("repo_id", metavar="REPO_ID", help="model repo, OWNER/NAME")
    parser.add_argument("--revision", default=None, help="branch, tag or commit id (default: main)")
    parser.add_argument(
        "--out", default=None, metavar="DIR",
        help="copy the files into DIR (default: keep them in the Hugging Face cache and print that path)",
    )


def run_pull(args: argparse.Namespace) -> int:
    folder = pull_pretrained(args.repo_id, revision=args.revision, out_dir=args.out)
    print(folder)
    return 0
