"""What a pushed model repo holds, and the end-of-training push.

Always the deployable model: RepLinear branches folded into the base weights (`DepthLewmPolicy.merged`),
`config.json` with `replinear_rank = 0`, `model.safetensors` without branch tensors, the pre/post
processors, `train_config.json` and a model card. Both ways of pushing produce these same files:

    depth-wm push CHECKPOINT_OR_EXPORT OWNER/NAME          (push_pull.py: from any checkpoint or export)
    lerobot-train ... --policy.repo_id=OWNER/NAME          (LeRobot's end-of-training push: the policy's
                                                            `push_model_to_hub` delegates here, LeRobot then
                                                            pushes the processors itself)

Everything is staged in a temporary folder and uploaded as one commit, so a failed or interrupted push
changes neither the local files nor the repo. This module works on a policy object it is given and never
imports the modeling code (which imports it), so the dependency runs one way.
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from lerobot_depth_wm.common.errors import CheckpointError, ConfigError
from lerobot_depth_wm.hub.access import check_repo_id, fail_fast_if_offline, upload_folder
from lerobot_depth_wm.hub.model_card import CARD_FILE, CardMetric, build_model_card
from lerobot_depth_wm.common.pretrained_files import BRANCH_SUFFIXES, CONFIG_FILE, TRAIN_CONFIG_FILE, check_pretrained_files

if TYPE_CHECKING:
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.policies.pretrained import PreTrainedPolicy  # a DepthLewmPolicy: given, never imported here

logger = logging.getLogger(__name__)

PROCESSOR_PREFIXES = ("policy_preprocessor", "policy_postprocessor")


def _merged_copy(policy: PreTrainedPolicy) -> PreTrainedPolicy:
    merged = policy.merged()
    branch_keys = [k for k in merged.state_dict() if k.endswith(BRANCH_SUFFIXES)]
    if branch_keys or getattr(merged.config, "replinear_rank", 0) != 0:
        raise CheckpointError(
            f"merge_policy left RepLinear branches ({branch_keys[:3]}, replinear_rank="
            f"{merged.config.replinear_rank}); refusing to upload unmerged weights."
        )
    return merged


def stage_policy(
    policy: PreTrainedPolicy,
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


def push_policy_from_training(
    policy: PreTrainedPolicy,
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
    fail_fast_if_offline(repo_id, note)
    if state_dict is not None:
        gathered = type(policy)(policy.config)
        gathered.load_state_dict(state_dict, strict=True)
        policy = gathered
    with tempfile.TemporaryDirectory(prefix="depth-wm-push-") as tmp:
        staged = stage_policy(policy, Path(tmp) / "repo", repo_id=repo_id, train_config=cfg)
        info = upload_folder(
            staged, repo_id, private=policy.config.private, revision=None,
            message="Upload merged depth_lewm policy (end of training)", note=note,
        )
    logger.info(f"Model pushed to {info.repo_url.url}")  # lerobot.jobs watches for this exact line
    return info.commit_url
