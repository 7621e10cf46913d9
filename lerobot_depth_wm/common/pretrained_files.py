"""Pretrained folders on disk: where they are, what they must hold, where an output may go.

One place answers, for every command that reads or writes a policy folder (export, push, pull, eval,
`from_pretrained`):
- `find_pretrained_dir`: the pretrained folder inside an export, a checkpoint step or a training output dir;
- `check_pretrained_files`: our policy type, safetensors weights (never pickles), merged or not;
- `read_safetensors_header`: the tensor names and shapes of a weights file; a truncated, empty or garbled
  file is a CheckpointError naming it (safetensors' own parse errors name neither file nor fix);
- `check_output_dir`: an output folder may not be, contain or lie inside its input or any training run, and
  an existing one is replaced only when it holds the marker that export (and pull) write;
- `load_config`: a folder's policy config, parsed as LeRobot parses it but without leaving a file in /tmp;
- `resume_command`: how a stopped lerobot-train run continues from its last checkpoint.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from lerobot_depth_wm.common.errors import CheckpointError

POLICY_TYPE = "depth_lewm"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TRAIN_CONFIG_FILE = "train_config.json"
PICKLE_SUFFIXES = (".bin", ".pt", ".pth", ".ckpt", ".pkl", ".pickle")
BRANCH_SUFFIXES = (".branch_a", ".branch_b")  # RepLinear's training-only tensors (model/replinear.py)
# Written last into every `depth-wm export` / `pull --out` folder: only a folder holding it may be replaced.
OUTPUT_MARKER = ".depth-wm-output"
# What makes a folder part of a training run (lerobot-train's layout): never an output location.
TRAINING_RUN_ENTRIES = ("checkpoints", "training_state", TRAIN_CONFIG_FILE)
MAX_HEADER_BYTES = 100_000_000  # safetensors' own limit on the JSON header
SAFETENSORS_FIX = "truncated or not a safetensors file; re-download or re-export it"


def read_safetensors_header(path: str | Path) -> dict[str, tuple[int, ...]]:
    """{tensor name: shape} of a safetensors file, checked against the file size (nothing is loaded).

    Format: 8-byte little-endian header length N, N bytes of JSON {name: {dtype, shape, data_offsets}},
    then the tensor bytes; every `data_offsets` end must lie inside the file.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            prefix = fh.read(8)
            n = int.from_bytes(prefix, "little") if len(prefix) == 8 else -1
            if not 2 <= n <= min(MAX_HEADER_BYTES, size - 8):
                raise ValueError(f"{size} bytes, header length {n}")
            header = json.loads(fh.read(n))
        shapes, data_bytes = {}, size - 8 - n
        for name, entry in header.items():
            if name == "__metadata__":
                continue
            start, end = entry["data_offsets"]
            if not 0 <= start <= end <= data_bytes:
                raise ValueError(f"tensor {name!r} ends at byte {end} of {data_bytes}")
            shapes[name] = tuple(int(d) for d in entry["shape"])
    except OSError as err:
        raise CheckpointError(f"{path}: cannot be read ({err.strerror}).") from err
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: {SAFETENSORS_FIX} ({err}).") from err
    return shapes


def load_config(model_id: str | Path, cli_overrides: list[str] | tuple[str, ...] = (), **hub_kwargs):
    """`PreTrainedConfig.from_pretrained(model_id)`, for a local folder without its leftover temporary file.

    LeRobot 0.6.1 re-writes the config without its "type" tag to `NamedTemporaryFile(delete=False)` for draccus
    and never removes it: one file in /tmp per load. For a folder this parses it the same way (the registered
    class of its "type", draccus, `cli_overrides`) through a temporary folder that is removed; a Hub repo id
    goes to LeRobot's own loader (its download logic), leftover file included.
    """
    from lerobot.configs.policies import PreTrainedConfig

    config_file = Path(model_id) / CONFIG_FILE
    if not config_file.is_file():
        return PreTrainedConfig.from_pretrained(str(model_id), cli_overrides=list(cli_overrides), **hub_kwargs)
    import draccus

    config = json.loads(config_file.read_text())
    policy_type = config.pop("type", None)
    if policy_type is None:
        raise CheckpointError(f"{config_file} has no \"type\" field: not a LeRobot policy config.")
    try:
        config_cls = PreTrainedConfig.get_choice_class(policy_type)
    except Exception as err:  # draccus raises a bare KeyError-like error for an unknown choice
        raise CheckpointError(f"{config_file}: policy type {policy_type!r} is not registered (known: "
                              f"{sorted(PreTrainedConfig.get_known_choices())}); install its plugin.") from err
    with tempfile.TemporaryDirectory(prefix="depth-wm-config-") as tmp:
        untyped = Path(tmp) / CONFIG_FILE
        untyped.write_text(json.dumps(config))
        with draccus.config_type("json"):
            return draccus.parse(config_cls, str(untyped), args=list(cli_overrides))


def _pickled(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix in PICKLE_SUFFIXES) if folder.is_dir() else []


def find_pretrained_dir(path: str | Path) -> Path:
    """The pretrained folder inside an export, a checkpoint step folder or a lerobot-train output folder."""
    path = Path(path).expanduser()
    candidates = [path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"]
    for candidate in candidates:
        if (candidate / CONFIG_FILE).is_file() and (candidate / WEIGHTS_FILE).is_file():
            return candidate
    if not path.exists():
        raise CheckpointError(f"{path} does not exist. Pass a `depth-wm export` folder or a lerobot-train checkpoint.")
    pickled = _pickled(path)
    hint = f" It holds pickled weights {pickled}, which depth-wm never loads (unsafe)." if pickled else ""
    raise CheckpointError(
        f"{path} is not a pretrained folder: none of {[str(c) for c in candidates]} has both {CONFIG_FILE} and "
        f"{WEIGHTS_FILE}.{hint} Pass a `depth-wm export` folder, a checkpoint (<output_dir>/checkpoints/<step>) "
        "or a lerobot-train output folder."
    )


def check_pretrained_files(folder: Path, *, merged: bool) -> dict:
    """Check a pretrained folder before loading it: our policy type, readable safetensors, (no) branches.

    Returns the parsed config.json. Raises CheckpointError naming the file, the key and the fix.
    """
    folder = Path(folder)
    config_path, weights_path = folder / CONFIG_FILE, folder / WEIGHTS_FILE
    if not config_path.is_file():
        raise CheckpointError(
            f"{folder} has no {CONFIG_FILE}: pass a pretrained-model folder, e.g. "
            "OUTPUT_DIR/checkpoints/last/pretrained_model or a `depth-wm export` output."
        )
    try:
        config = json.loads(config_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{config_path} is not valid JSON ({err}).") from err
    if not isinstance(config, dict) or config.get("type") != POLICY_TYPE:
        found = config.get("type") if isinstance(config, dict) else type(config).__name__
        raise CheckpointError(
            f"{config_path}: policy type {found!r}, not {POLICY_TYPE!r}. This is a checkpoint of another "
            "LeRobot policy; load it with that policy's class (lerobot.policies.factory)."
        )
    if not weights_path.is_file():
        pickled = _pickled(folder)
        hint = (f" Found pickled weights {pickled}: pickled files can run code on load and are never loaded; "
                "re-save them as safetensors in a trusted environment." if pickled else "")
        raise CheckpointError(f"{folder} has no {WEIGHTS_FILE}.{hint}")
    branch_keys = [k for k in read_safetensors_header(weights_path) if k.endswith(BRANCH_SUFFIXES)]
    if merged and (branch_keys or config.get("replinear_rank", 0) != 0):
        example = branch_keys[0] if branch_keys else f"replinear_rank={config.get('replinear_rank')}"
        raise CheckpointError(
            f"{folder} holds RepLinear training branches ({len(branch_keys)} tensors, e.g. {example!r}) where a "
            "merged model is expected. Merge them first: `depth-wm export CHECKPOINT OUT` (or push the checkpoint "
            "with `depth-wm push`, which merges on the fly)."
        )
    return config


def resume_command(output_dir: str | Path) -> str:
    """The `lerobot-train` command line that continues the run in `output_dir` from `checkpoints/last`."""
    config = Path(output_dir).absolute() / "checkpoints" / "last" / "pretrained_model" / TRAIN_CONFIG_FILE
    return f"`lerobot-train --resume=true --config_path={config}`"


def _training_run(folder: Path) -> bool:
    """lerobot-train's layout (a pulled folder holds train_config.json too, but also our marker)."""
    return not (folder / OUTPUT_MARKER).is_file() and any((folder / e).exists() for e in TRAINING_RUN_ENTRIES)


def check_output_dir(out: str | Path, inputs: list[str | Path], *, flag: str, overwrite: bool) -> Path:
    """Refuse an output folder that would destroy an input or a training run; returns it resolved.

    OUT may not be, contain, or lie inside any of `inputs` or any training run (a folder holding
    checkpoints/, training_state/ or train_config.json). An existing OUT is replaced only with `overwrite`
    and only when it holds OUTPUT_MARKER (i.e. it is a previous export or pull).
    """
    out = Path(out).expanduser().resolve()
    for source in inputs:
        source = Path(source).expanduser().resolve()
        if out == source or source in out.parents or out in source.parents:
            relation = "is" if out == source else ("lies inside" if source in out.parents else "contains")
            raise CheckpointError(
                f"{flag} {out} {relation} the input {source}; writing there would destroy it. Choose a folder "
                "outside the input (nothing was written)."
            )
    for folder in (out, *out.parents):
        if folder.is_dir() and _training_run(folder):
            raise CheckpointError(
                f"{flag} {out} {'is' if folder == out else 'lies inside'} the training run {folder}; writing there "
                "could delete checkpoints. Choose a folder outside any training output (nothing was written)."
            )
    if out.exists():
        if not out.is_dir():
            raise CheckpointError(f"{flag} {out} is a file; choose a new folder (nothing was written).")
        if any(out.iterdir()):
            if not (out / OUTPUT_MARKER).is_file():
                raise CheckpointError(
                    f"{flag} {out} exists and was not written by `depth-wm export` or `pull`, and only such a folder "
                    "is ever replaced. Choose a new folder (nothing was written)."
                )
            if not overwrite:
                raise CheckpointError(f"{flag} {out} already exists (a previous export); choose a new folder or pass --overwrite.")
    return out


def staging_dir(out: Path) -> Path:
    """The hidden sibling an output is built in before its final rename (`.<name>.partial`)."""
    return out.parent / f".{out.name}.partial"


def write_marker(folder: Path, source: Path) -> None:
    """The last file of a complete export / pull: what it came from (and that it may be replaced)."""
    (folder / OUTPUT_MARKER).write_text(json.dumps({"written_by": "depth-wm", "source": str(source)}) + "\n")


def replace_dir(staged: Path, out_dir: Path) -> None:
    """Move a complete `staged` folder to `out_dir`, replacing a previous output (checked by the caller)."""
    old = out_dir.parent / f".{out_dir.name}.old"
    shutil.rmtree(old, ignore_errors=True)
    if out_dir.exists():
        os.rename(out_dir, old)
    os.rename(staged, out_dir)
    shutil.rmtree(old, ignore_errors=True)
