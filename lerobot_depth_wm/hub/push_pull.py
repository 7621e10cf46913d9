"""`depth-wm push|pull`: merged-only uploads of a checkpoint or export, safe downloads.

`push` loads a checkpoint or export strictly, merges it and uploads the files of model_repo.py (config,
merged weights, processors, train config, model card) as one commit. Downloads never fetch pickled files
(`*.bin`, `*.pt`, ...): only safetensors, JSON and Markdown, and the download is checked (policy type, no
branch tensors, strict load) before it is handed back. `pull --out DIR` builds DIR in a hidden sibling
and renames it into place when the check passed; DIR follows export's rules (never inside a training run,
replaced only when it holds a previous export or pull).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from lerobot_depth_wm.common.errors import CheckpointError
from lerobot_depth_wm.hub.access import ALLOWED_PATTERNS, check_repo_id, fail_fast_if_offline, hub_errors, upload_folder
from lerobot_depth_wm.hub.card_metrics import card_metrics, load_results
from lerobot_depth_wm.hub.model_repo import stage_policy
from lerobot_depth_wm.common.pretrained_files import (
    CONFIG_FILE,
    PICKLE_SUFFIXES,
    TRAIN_CONFIG_FILE,
    WEIGHTS_FILE,
    check_output_dir,
    check_pretrained_files,
    find_pretrained_dir,
    load_config,
    replace_dir,
    staging_dir,
    write_marker,
)
from lerobot_depth_wm.common.safe_write import writing


def stage_checkpoint(
    source: str | Path, out_dir: Path, *, repo_id: str, results: dict | None = None, results_model: str | None = None
) -> Path:
    """Load a checkpoint or export strictly, merge it, and stage its repo contents in `out_dir`."""
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy  # registers the policy type and its processor step

    folder = find_pretrained_dir(source)
    raw_config = check_pretrained_files(folder, merged=False)
    metrics = card_metrics(results, model=results_model, model_dir=folder)[0] if results else None
    config = load_config(folder)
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
    fail_fast_if_offline(repo_id, note)
    with tempfile.TemporaryDirectory(prefix="depth-wm-push-") as tmp:
        staged = stage_checkpoint(
            source, Path(tmp) / "repo", repo_id=repo_id, results=results_dict, results_model=results_model
        )
        info = upload_folder(staged, repo_id, private=private, revision=revision, message="Upload merged depth_lewm policy", note=note)
    return info.commit_url


def pull_pretrained(repo_id: str, *, revision: str | None = None, out_dir: str | Path | None = None) -> Path:
    """Download a merged depth_lewm policy (safetensors/JSON/Markdown only) and check it loads strictly.

    Returns the local folder: `out_dir` when given, else the snapshot in the Hub cache.
    """
    check_repo_id(repo_id)
    if out_dir is None:
        return _pull(repo_id, revision, None)
    out_dir = check_output_dir(out_dir, [], flag="--out", overwrite=True)  # local problems first, before any request
    # One pull per --out at a time; a full disk and SIGTERM / SIGHUP end in one line (common/safe_write.py).
    with writing(out_dir, what="--out", staging=staging_dir(out_dir)):
        return _pull(repo_id, revision, check_output_dir(out_dir, [], flag="--out", overwrite=True))


def _pull(repo_id: str, revision: str | None, out_dir: Path | None) -> Path:
    from huggingface_hub import HfApi, snapshot_download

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
        if out_dir is None:
            path = snapshot_download(repo_id, revision=info.sha, allow_patterns=ALLOWED_PATTERNS)  # pinned commit
        else:
            staging = staging_dir(out_dir)
            shutil.rmtree(staging, ignore_errors=True)  # left by an interrupted pull
            path = snapshot_download(repo_id, revision=info.sha, allow_patterns=ALLOWED_PATTERNS, local_dir=str(staging))
    try:
        folder = Path(path)
        check_pretrained_files(folder, merged=True)
        from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

        DepthLewmPolicy.from_pretrained(str(folder))  # strict: raises CheckpointError on any mismatch
        if out_dir is None:
            return folder
        shutil.rmtree(folder / ".cache", ignore_errors=True)  # huggingface_hub's download bookkeeping
        write_marker(folder, Path(f"{repo_id}@{info.sha}"))
        replace_dir(folder, out_dir)
        return out_dir
    finally:
        if out_dir is not None:
            shutil.rmtree(staging_dir(out_dir), ignore_errors=True)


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
