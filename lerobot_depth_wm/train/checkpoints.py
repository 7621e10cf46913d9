"""`lerobot-train` for depth_lewm under faults: one trainer per run, complete checkpoints, resumes, a full disk.

LeRobot 0.6.1 writes a checkpoint in place (`checkpoints/<step>/`), then moves `checkpoints/last` to it by
removing the link and making it again; `--resume=true` trusts whatever `--config_path` names. `install()`
wraps four of its functions, for depth_lewm runs only (other policies keep LeRobot's behaviour):
- `save_checkpoint` writes into `checkpoints/.<step>.partial/`, fsyncs every file, writes the manifest
  `depth_wm_checkpoint.json` (size and SHA-256 of every other file) last, renames the folder to `<step>`
  and then repoints `last` atomically (a new link renamed over the old one). A full disk removes the
  partial folder and is one DiskFullError; the previous checkpoint and `last` are untouched.
- `update_last_checkpoint` leaves `last` alone for a checkpoint written that way (it was repointed).
- `TrainPipelineConfig.validate` takes the output_dir's lock (safe_write.output_lock, held until the
  process ends; rank 0 only), refuses an existing output_dir or an incomplete checkpoint in one line, and on
  resume drops what the killed run logged after the checkpoint (curves.jsonl) and its partial checkpoints.
- `parser.extract_path_fields_from_config` (LeRobot's first look at `--config_path`): a resume whose
  `checkpoints/last` is missing (killed during the first checkpoint, or in LeRobot's unlink/link window)
  continues from the newest complete checkpoint, or fails in one line when there is none.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import functools
import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

from lerobot_depth_wm.common.errors import CheckpointError, DepthWMError
from lerobot_depth_wm.common.pretrained_files import resume_command
from lerobot_depth_wm.common.safe_write import (DiskFullError, disk_full_cause, free_bytes, human_bytes, output_lock,
                                                tree_bytes)
from lerobot_depth_wm.train import curves

MANIFEST = "depth_wm_checkpoint.json"
PARTIAL_SUFFIX = ".partial"
# What LeRobot writes into every checkpoint: a folder without a manifest (written before manifests, or by
# LeRobot alone) counts as complete when these are there and non-empty.
REQUIRED_FILES = ("pretrained_model/config.json", "pretrained_model/model.safetensors",
                  "pretrained_model/train_config.json", "training_state/training_step.json")
TRAIN_CONFIG = Path("pretrained_model") / "train_config.json"

_written: set[str] = set()  # checkpoint folders this process wrote (and pointed `last` at) itself
_locks = contextlib.ExitStack()  # the output_dir lock, held until the process ends
_locked: set[str] = set()
_redirects: dict[str, Path] = {}  # --config_path as given -> the complete checkpoint resumed instead


class TrainOutputError(DepthWMError):
    """A training run's output_dir cannot be used as asked (exists, or holds no complete checkpoint)."""


def is_depth_lewm(cfg) -> bool:
    return getattr(getattr(cfg, "policy", None), "type", None) == "depth_lewm"


def _main_rank() -> bool:
    return int(os.environ.get("RANK", "0")) == 0


# ----------------------------------------------------------------------------------------------- the lock
def hold_run_lock(output_dir: str | Path) -> None:
    """Take `output_dir`'s lock for the rest of this process (OutputBusyError at once if another process
    holds it). Rank 0 only under torchrun / accelerate: one lock per run. Idempotent."""
    if not _main_rank():
        return
    key = str(Path(output_dir).resolve())
    if key in _locked:
        return
    _locks.enter_context(output_lock(output_dir, "--output_dir", "lerobot-train"))
    _locked.add(key)


atexit.register(_locks.close)  # the lock file goes at a normal exit; the kernel drops the lock however it ends


# ----------------------------------------------------------------------------------------------- completeness
def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def checkpoint_problem(folder: Path) -> str | None:
    """Why checkpoint `folder` is not complete, or None when it is (its manifest matches every file)."""
    folder = Path(folder)
    if folder.name.endswith(PARTIAL_SUFFIX):
        return "it was being written when the run stopped"
    manifest = folder / MANIFEST
    if not manifest.is_file():
        for name in REQUIRED_FILES:
            if not (folder / name).is_file() or (folder / name).stat().st_size == 0:
                return f"{name} is missing or empty"
        return None
    try:
        files = json.loads(manifest.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return f"its manifest {MANIFEST} is unreadable"
    for name, (size, sha256) in files.items():
        path = folder / name
        if not path.is_file():
            return f"{name} is missing"
        if path.stat().st_size != size:
            return f"{name} has {path.stat().st_size} bytes where {size} were written"
        if _sha256(path) != sha256:
            return f"{name} differs from what was written (SHA-256 mismatch)"
    return None


def newest_complete(output_dir: Path) -> Path | None:
    """The run's newest complete checkpoint (checked newest first, each against its manifest), or None."""
    folders = sorted((Path(output_dir) / "checkpoints").glob("[0-9]*"), key=lambda p: p.name, reverse=True)
    return next((f for f in folders if f.is_dir() and checkpoint_problem(f) is None), None)


def _partials(output_dir: Path) -> list[Path]:
    return sorted((Path(output_dir) / "checkpoints").glob(f".*{PARTIAL_SUFFIX}"))


def checkpoint_step(folder: Path) -> int:
    return int(json.loads((Path(folder) / "training_state" / "training_step.json").read_text())["step"])


# ----------------------------------------------------------------------------------------------- writing
def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_manifest(folder: Path, step: int) -> None:
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        _fsync(path)
        files[str(path.relative_to(folder))] = [path.stat().st_size, _sha256(path)]
    for sub in sorted({p for p in folder.rglob("*") if p.is_dir()} | {folder}):
        _fsync(sub)
    manifest = folder / MANIFEST
    manifest.write_text(json.dumps({"step": int(step), "files": files}, indent=1))
    _fsync(manifest)
    _fsync(folder)


def _publish(staging: Path, final: Path) -> None:
    """Rename the complete `staging` folder to `final` (replacing an older one of the same step), then point
    `last` at it by renaming a new link over the old one: `last` always names a complete checkpoint."""
    old = final.with_name(f".{final.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():  # a resume from an earlier checkpoint trains this step again
        os.rename(final, old)
    os.rename(staging, final)
    link = final.parent / "last"
    tmp = final.parent / ".last.new"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    tmp.symlink_to(final.name)
    os.replace(tmp, link)
    _fsync(final.parent)
    shutil.rmtree(old, ignore_errors=True)
    _written.add(str(final.absolute()))


def _full_disk(cfg, final: Path, code: int, filename: str | None) -> DiskFullError:
    out = Path(cfg.output_dir).absolute()
    where = f" writing {filename}" if filename else ""
    if code == errno.EFBIG:
        cause = f"{os.strerror(code)} (a file-size limit, `ulimit -f`, or the filesystem's largest file)"
    else:
        cause = f"{os.strerror(code)}; {human_bytes(free_bytes(out))} is free now that it was removed"
    last = out / "checkpoints" / "last"
    kept = (f"The previous checkpoint ({last.resolve().name}, {human_bytes(tree_bytes(last.resolve()))}) and `last` "
            f"are intact: free space, then resume with {resume_command(out)}" if last.exists() else
            f"No checkpoint had been completed yet: free space, then start the run again (remove {out} first)")
    return DiskFullError(f"--output_dir {out}: checkpoint {final.name} could not be written: {cause}{where}. {kept}.")


def _atomic_save(save_checkpoint):
    """Wrap LeRobot's `save_checkpoint(checkpoint_dir, step, cfg, ...)` (see the module docstring)."""

    @functools.wraps(save_checkpoint)
    def wrapper(checkpoint_dir, step, cfg, *args, **kwargs):
        if not is_depth_lewm(cfg):
            return save_checkpoint(checkpoint_dir, step, cfg, *args, **kwargs)
        final = Path(checkpoint_dir)
        staging = final.with_name(f".{final.name}{PARTIAL_SUFFIX}")
        shutil.rmtree(staging, ignore_errors=True)  # left by a run killed while writing this step
        try:
            save_checkpoint(staging, step, cfg, *args, **kwargs)
            _write_manifest(staging, step)
            _publish(staging, final)
        except BaseException as err:
            shutil.rmtree(staging, ignore_errors=True)
            full = disk_full_cause(err) if isinstance(err, Exception) else None
            if full is not None:
                raise _full_disk(cfg, final, *full) from None
            raise

    wrapper.depth_lewm_checkpoints = True
    return wrapper


def _keep_published_last(update_last_checkpoint):
    @functools.wraps(update_last_checkpoint)
    def wrapper(checkpoint_dir, *args, **kwargs):
        if str(Path(checkpoint_dir).absolute()) in _written:
            return None  # `last` already names it (moved atomically by _publish)
        return update_last_checkpoint(checkpoint_dir, *args, **kwargs)

    wrapper.depth_lewm_checkpoints = True
    return wrapper


# ----------------------------------------------------------------------------------------------- resuming
def _is_resume() -> bool:
    from lerobot.configs import parser

    return (parser.parse_arg("resume") or "").lower() in ("true", "1", "yes")


def _run_of(config_path: str | Path) -> Path | None:
    """The output_dir of `<out>/checkpoints/<name>/pretrained_model[/train_config.json]` when that run was
    written by depth_lewm (a partial checkpoint, a manifest or a depth_lewm config.json in it); else None."""
    policy_dir = Path(config_path).absolute()
    if policy_dir.name == TRAIN_CONFIG.name:
        policy_dir = policy_dir.parent
    checkpoints = policy_dir.parent.parent
    if policy_dir.name != "pretrained_model" or checkpoints.name != "checkpoints" or not checkpoints.is_dir():
        return None
    if _partials(checkpoints.parent) or any(checkpoints.glob(f"[0-9]*/{MANIFEST}")):
        return checkpoints.parent
    for config in checkpoints.glob("[0-9]*/pretrained_model/config.json"):
        with contextlib.suppress(OSError, ValueError):
            if json.loads(config.read_text()).get("type") == "depth_lewm":
                return checkpoints.parent
    return None


def _nothing_to_resume(out: Path) -> str:
    partial = [str(p) for p in _partials(out)] or [str(p) for p in (out / "checkpoints").glob("[0-9]*")]
    stopped = f" ({partial[0]} was being written when the run stopped)" if partial else ""
    return (f"--resume=true: {out} holds no complete checkpoint to resume from{stopped}. Start the run again "
            f"without --resume, after removing {out} (`rm -r {out}`) or with another --output_dir.")


def _resolve_missing_config(extract):
    """Wrap `parser.extract_path_fields_from_config`: a resume naming `checkpoints/last` that is not there
    continues from the newest complete checkpoint (a warning says which), or fails in one line."""

    @functools.wraps(extract)
    def wrapper(config_path, *args, **kwargs):
        if not config_path or Path(config_path).exists() or not _is_resume():
            return extract(config_path, *args, **kwargs)
        out = _run_of(config_path)
        if out is None:
            return extract(config_path, *args, **kwargs)
        hold_run_lock(out)  # a run still writing its first checkpoint is busy, not empty
        named = Path(config_path).absolute()
        named_checkpoint = (named.parent if named.name == TRAIN_CONFIG.name else named).parent
        complete = newest_complete(out)
        if complete is None:
            raise TrainOutputError(_nothing_to_resume(out))
        target = complete / TRAIN_CONFIG
        if named_checkpoint.name != "last":
            raise CheckpointError(
                f"--config_path {config_path}: checkpoint {named_checkpoint.name} does not exist or is incomplete. "
                f"Resume from the newest complete one: `lerobot-train --resume=true --config_path={target}`.")
        print(f"WARNING: {named_checkpoint} is missing (the run stopped while moving it); resuming from the newest "
              f"complete checkpoint, {complete}.", file=sys.stderr)
        _redirects[str(config_path)] = target
        return extract(str(target), *args, **kwargs)

    wrapper.depth_lewm_checkpoints = True
    return wrapper


def _resume_redirected(resolve):
    """Wrap `TrainPipelineConfig._resolve_resume_checkpoint` to resume where `_resolve_missing_config` chose."""

    @functools.wraps(resolve)
    def wrapper(self, *args, **kwargs):
        from lerobot.configs import parser

        target = _redirects.get(parser.parse_arg("config_path") or "")
        if target is None:
            return resolve(self, *args, **kwargs)
        self.checkpoint_path = target.parent.parent
        if self.policy is not None:
            self.policy.pretrained_path = target.parent
        return None

    wrapper.depth_lewm_checkpoints = True
    return wrapper


def _exists_message(out: Path) -> str:
    complete = newest_complete(out)
    if complete is not None:
        return (f"--output_dir {out} already holds a run (last complete checkpoint: {complete.name}). Resume it "
                f"with {resume_command(out)}, or choose another --output_dir.")
    return (f"--output_dir {out} already exists and holds no complete checkpoint. Remove it (`rm -r {out}`) and "
            "start the run again, or choose another --output_dir.")


def _guarded_validate(validate):
    """Wrap `TrainPipelineConfig.validate` for depth_lewm runs: the lock first, then LeRobot's checks, then
    the resumed checkpoint's completeness and the clean-up of what the stopped run left after it."""

    @functools.wraps(validate)
    def wrapper(self, *args, **kwargs):
        if not is_depth_lewm(self):
            return validate(self, *args, **kwargs)
        if self.output_dir is not None:
            out = Path(self.output_dir).absolute()
            hold_run_lock(out)
            if not self.resume and out.is_dir():
                raise TrainOutputError(_exists_message(out))
        result = validate(self, *args, **kwargs)
        out = Path(self.output_dir).absolute()
        hold_run_lock(out)
        if self.resume and self.checkpoint_path is not None:
            checkpoint = Path(self.checkpoint_path).resolve()  # `last` named as the step it points to
            problem = checkpoint_problem(checkpoint)
            if problem is not None:
                complete = newest_complete(checkpoint.parent.parent)
                instead = (f"Resume from the newest complete one: `lerobot-train --resume=true "
                           f"--config_path={complete / TRAIN_CONFIG}`" if complete else
                           f"No complete checkpoint is left: start the run again without --resume, after "
                           f"removing {out}")
                raise CheckpointError(f"--config_path: checkpoint {checkpoint} is incomplete: {problem}. {instead}.")
            if _main_rank():
                _resume_at(out, checkpoint_step(checkpoint))
        return result

    wrapper.depth_lewm_checkpoints = True
    return wrapper


def _resume_at(out: Path, step: int) -> None:
    """A resumed run restarts after `step`: drop the partial checkpoints and the curve lines of the steps
    after it that the stopped run left behind (they are trained and logged again)."""
    for partial in _partials(out):
        shutil.rmtree(partial, ignore_errors=True)
    curves.truncate_after(out / curves.CURVES_FILE, step)


def install() -> None:
    """Put the wrappers in front of LeRobot's functions (idempotent); see the module docstring."""
    from lerobot.common import train_utils
    from lerobot.configs import parser
    from lerobot.configs.train import TrainPipelineConfig

    if getattr(train_utils.save_checkpoint, "depth_lewm_checkpoints", False):
        return
    originals = {"save_checkpoint": train_utils.save_checkpoint,
                 "update_last_checkpoint": train_utils.update_last_checkpoint}
    wrapped = {"save_checkpoint": _atomic_save(originals["save_checkpoint"]),
               "update_last_checkpoint": _keep_published_last(originals["update_last_checkpoint"])}
    for name, fn in wrapped.items():
        setattr(train_utils, name, fn)
        # lerobot_train imported them by name before the plugin scan (as a module, or run as __main__)
        for module in (sys.modules.get("lerobot.scripts.lerobot_train"), sys.modules.get("__main__")):
            if module is not None and getattr(module, name, None) is originals[name]:
                setattr(module, name, fn)
    parser.extract_path_fields_from_config = _resolve_missing_config(parser.extract_path_fields_from_config)
    TrainPipelineConfig._resolve_resume_checkpoint = _resume_redirected(TrainPipelineConfig._resolve_resume_checkpoint)
    TrainPipelineConfig.validate = _guarded_validate(TrainPipelineConfig.validate)
