"""The model card (README.md) of a pushed policy: YAML metadata (library lerobot, tags, datasets,
model-index from a `depth-wm eval` results.json) and a short description of the model and its training.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from lerobot_depth_wm.common.pretrained_files import POLICY_TYPE

CARD_FILE = "README.md"
CARD_TAGS = ["robotics", "lerobot", POLICY_TYPE, "world-model", "jepa", "depth-regularization"]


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
