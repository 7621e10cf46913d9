"""Integrity from conversion to use: what `depth-wm convert` wrote is what every reader reads.

The converter writes `meta/depth_wm_manifest.json` into the staging folder last, before publishing: the size
and SHA-256 of every other file of the dataset. It is an ordinary file under meta/, which LeRobot neither
reads nor minds; `LeRobotDataset.push_to_hub` uploads it and downloads bring it back with the rest of meta/.

Readers check a dataset before using it (`check_dataset`, one DatasetIntegrityError naming the first damaged
file and the fix): `depth-wm eval` and `compare` (eval/data.py: load_dataset), `monitor` (dataset sources and
--reference go through the same loader) and lerobot-train's pre-flight for depth_lewm runs
(`check_training_data`, called from train/streaming.py's make_dataset wrapper). A check
- hashes every file the reader opens (meta/, data/, the videos of the keys it decodes) and compares it with
  the manifest, streaming each file (SHA-256 runs at ~1 GB/s; these are small files): no size-and-mtime
  shortcut, a flipped byte in the middle of a parquet file is found;
- refuses files under meta/, data/ or those videos/ folders that the manifest does not list (LeRobot reads
  parquet files by glob, so an extra one would be read);
- checks that every floating-point column of the data files is finite;
- for a dataset without a manifest (converted by other tools), decodes the first and last frame of every
  episode of each video it opens instead, and says on stderr that its content could not be verified.
`depth-wm verify DATASET` (local folder or Hub repo id) runs every check on every file and frame range and
lists every problem.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_depth_wm.common.errors import DepthWMError

MANIFEST_FILE = "meta/depth_wm_manifest.json"
MANIFEST_FORMAT = 1
READ_FOLDERS = ("meta", "data", "videos")  # what LeRobot reads from a dataset folder (parquet by glob)
HASH_BLOCK = 1 << 20
DECODE_TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s
VERIFY_DECODE_CHUNK = 64  # frames per decode call when `verify` decodes whole episodes


class DatasetIntegrityError(DepthWMError):
    """A dataset's files are not what the converter wrote, hold non-finite numbers or undecodable video."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with one file of a dataset (`path` relative to the dataset root)."""

    path: str
    what: str
    changed: bool = False  # differs from the manifest (rather than, e.g., non-finite as written)

    def __str__(self) -> str:
        return f"{self.path}: {self.what}"


# ----------------------------------------------------------------------------------------------- writing
def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(HASH_BLOCK), b""):
            h.update(block)
    return h.hexdigest()


def _dataset_files(root: Path) -> list[str]:
    """Relative paths of every file under `root` except the manifest, sorted."""
    out = []
    for dirpath, _, files in os.walk(root):
        for name in files:
            rel = Path(dirpath, name).relative_to(root).as_posix()
            if rel != MANIFEST_FILE:
                out.append(rel)
    return sorted(out)


def write_manifest(root: str | Path, written_by: str = "depth-wm convert") -> Path:
    """Record the size and SHA-256 of every file of the dataset at `root` in MANIFEST_FILE (written last)."""
    root = Path(root)
    files = {rel: {"size": (root / rel).stat().st_size, "sha256": sha256_file(root / rel)} for rel in _dataset_files(root)}
    path = root / MANIFEST_FILE
    manifest = {"format": MANIFEST_FORMAT, "written_by": written_by, "algorithm": "sha256", "files": files}
    path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return path


def load_manifest(root: str | Path) -> dict | None:
    """The manifest's {relative path: {"size", "sha256"}}, None without one; DatasetIntegrityError if unreadable."""
    path = Path(root) / MANIFEST_FILE
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
        files = manifest["files"]
        if manifest.get("algorithm") != "sha256" or not all({"size", "sha256"} <= set(v) for v in files.values()):
            raise ValueError("unknown layout")
    except (OSError, ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as err:
        raise DatasetIntegrityError(
            f"{path}: the dataset's manifest is unreadable ({err}); it was damaged after conversion. Re-convert the "
            "dataset."
        ) from err
    return files


# ----------------------------------------------------------------------------------------------- what a reader opens
def _info(root: Path) -> dict:
    return json.loads((root / "meta" / "info.json").read_text())


def _episodes_table(root: Path, columns: Iterable[str]) -> dict[str, np.ndarray]:
    """Columns of meta/episodes/*/*.parquet (all files, in order) as numpy arrays."""
    import pyarrow.parquet as pq

    parts = [pq.read_table(p, columns=list(columns)) for p in sorted((root / "meta" / "episodes").glob("*/*.parquet"))]
    if not parts:
        raise FileNotFoundError(root / "meta" / "episodes")
    return {c: np.concatenate([np.asarray(t.column(c).to_numpy()) for t in parts]) for c in columns}


def _video_files(root: Path, info: dict, key: str, episodes: list[int] | None) -> dict[str, list[int]]:
    """{video file (relative): [episode indices stored in it]} of `key` for the chosen episodes."""
    cols = ("episode_index", f"videos/{key}/chunk_index", f"videos/{key}/file_index")
    table = _episodes_table(root, cols)
    out: dict[str, list[int]] = {}
    for ep, chunk, file in zip(*(table[c] for c in cols)):
        if episodes is None or int(ep) in episodes:
            rel = info["video_path"].format(video_key=key, chunk_index=int(chunk), file_index=int(file))
            out.setdefault(rel, []).append(int(ep))
    return out


def _under(rel: str, folders: Iterable[str]) -> bool:
    return any(rel.startswith(f.rstrip("/") + "/") for f in folders)


# ----------------------------------------------------------------------------------------------- checks
def _hash_problems(root: Path, manifest: dict, wanted: Callable[[str], bool], read_by_glob: Iterable[str]) -> list[Problem]:
    """Files the manifest lists (those `wanted`) that are missing, resized or changed; unlisted files that
    LeRobot would read (under `read_by_glob`)."""
    problems = []
    for rel, entry in sorted(manifest.items()):
        if not wanted(rel):
            continue
        path = root / rel
        if not path.is_file():
            problems.append(Problem(rel, "missing (the manifest lists it)", True))
            continue
        size = path.stat().st_size
        if size != entry["size"]:
            problems.append(Problem(rel, f"{size} bytes where the converter wrote {entry['size']}", True))
        elif sha256_file(path) != entry["sha256"]:
            problems.append(Problem(rel, "content differs from what the converter wrote (SHA-256 mismatch)", True))
    folders = list(read_by_glob)
    for rel in _dataset_files(root):
        if rel not in manifest and _under(rel, folders) and wanted(rel):
            problems.append(Problem(rel, "not written by the converter (not in the manifest), and LeRobot would read it",
                                    True))
    return problems


def _first_bad(values: np.ndarray) -> int | None:
    bad = np.flatnonzero(~np.isfinite(values))
    return int(bad[0]) if len(bad) else None


def finite_problems(root: Path, data_files: Iterable[str], limit: int | None = 1) -> list[Problem]:
    """Non-finite (NaN, inf or missing) values in the floating-point columns of the data parquet files;
    at most `limit` per file (None: one per column)."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    problems = []
    for rel in data_files:
        try:
            table = pq.read_table(root / rel)
        except Exception as err:  # pyarrow raises its own ArrowInvalid / OSError for a damaged file
            problems.append(Problem(rel, f"cannot be read as parquet ({err})"))
            continue
        found = []
        for name in table.column_names:
            column = table.column(name).combine_chunks()
            typ = column.type
            if pa.types.is_floating(typ):
                values, parents = column.to_numpy(zero_copy_only=False), None
            elif (pa.types.is_list(typ) or pa.types.is_fixed_size_list(typ) or pa.types.is_large_list(typ)) \
                    and pa.types.is_floating(typ.value_type):
                values = column.flatten().to_numpy(zero_copy_only=False)
                parents = pc.list_parent_indices(column).to_numpy()
            else:
                continue
            values = np.asarray(values, dtype=np.float64)  # nulls became NaN
            i = _first_bad(values)
            if i is None:
                continue
            row = i if parents is None else int(parents[i])
            where = f"row {row}"
            if {"episode_index", "frame_index"} <= set(table.column_names):
                ep = table.column("episode_index")[row].as_py()
                frame = table.column("frame_index")[row].as_py()
                where = f"episode {ep}, frame {frame} (row {row})"
            n_bad = int((~np.isfinite(values)).sum())
            found.append(Problem(rel, f"`{name}` holds {n_bad} non-finite value(s) ({values[i]}), first at {where}"))
        problems += found if limit is None else found[:limit]
    return problems


def _depth_keys(info: dict) -> set[str]:
    return {k for k, f in info["features"].items() if (f.get("info") or {}).get("is_depth_map")}


def decode_problems(root: Path, info: dict, keys: Iterable[str], episodes: list[int] | None = None,
                    whole: bool = False, limit: int | None = 1) -> list[Problem]:
    """Video frames that cannot be decoded: the first and last frame of every episode of each key (every
    frame with `whole`); at most `limit` problems per video file."""
    from lerobot.datasets.video_utils import decode_video_frames

    from lerobot_depth_wm.common.video_backend import DEFAULT_VIDEO_BACKEND

    fps = float(info["fps"])
    depth = _depth_keys(info)
    problems = []
    for key in keys:
        cols = ("episode_index", "dataset_from_index", "dataset_to_index", f"videos/{key}/chunk_index",
                f"videos/{key}/file_index", f"videos/{key}/from_timestamp")
        table = _episodes_table(root, cols)
        per_file: dict[str, int] = {}
        for ep, lo, hi, chunk, file, t0 in zip(*(table[c] for c in cols)):
            if episodes is not None and int(ep) not in episodes:
                continue
            rel = info["video_path"].format(video_key=key, chunk_index=int(chunk), file_index=int(file))
            if limit is not None and per_file.get(rel, 0) >= limit:
                continue
            n = int(hi - lo)
            frames = list(range(n)) if whole else sorted({0, n - 1})
            chunks = [frames[i:i + VERIFY_DECODE_CHUNK] for i in range(0, len(frames), VERIFY_DECODE_CHUNK)] \
                if whole else [[f] for f in frames]
            for group in chunks:
                stamps = [float(t0) + f / fps for f in group]
                try:
                    decode_video_frames(root / rel, stamps, DECODE_TOLERANCE_S, DEFAULT_VIDEO_BACKEND,
                                        return_uint8=True, is_depth=key in depth)
                except Exception as err:
                    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                    span = f"frame {group[0]}" if len(group) == 1 else f"frames {group[0]}..{group[-1]}"
                    problems.append(Problem(rel, f"`{key}` of episode {int(ep)} does not decode at {span} "
                                                 f"({stamps[0]:.3f} s of the file): {first[:300]}"))
                    per_file[rel] = per_file.get(rel, 0) + 1
                    break
    return problems


def dataset_problems(root: str | Path, *, video_keys: Iterable[str] | None = None, episodes: list[int] | None = None,
                     thorough: bool = False) -> tuple[list[Problem], bool]:
    """Every problem of the dataset at `root` for a reader of `video_keys` (None: every video) and
    `episodes` (None: all). Returns (problems, whether a manifest vouched for the content)."""
    root = Path(root)
    manifest = load_manifest(root)
    try:
        info = _info(root)
        all_video = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        return [Problem("meta/info.json", f"unreadable ({type(err).__name__}: {err})", manifest is not None)], \
            manifest is not None
    keys = all_video if video_keys is None else [k for k in video_keys if k in all_video]
    problems: list[Problem] = []
    if manifest is not None and thorough:
        problems += _hash_problems(root, manifest, lambda rel: True, READ_FOLDERS)
    elif manifest is not None:
        meta_problems = _hash_problems(root, manifest, lambda rel: _under(rel, ["meta"]), ["meta"])
        problems += meta_problems
        if meta_problems:  # the episode table cannot be trusted to say which files hold what
            wanted = lambda rel: _under(rel, ["data", *(f"videos/{k}" for k in keys)])  # noqa: E731
        else:  # the episode table is as written: it says which video files the chosen episodes are in
            videos = {rel for k in keys for rel in _video_files(root, info, k, episodes)}
            wanted = lambda rel: _under(rel, ["data"]) or rel in videos or (  # noqa: E731
                episodes is None and _under(rel, [f"videos/{k}" for k in keys]))
        problems += _hash_problems(root, manifest, wanted, ["data", *(f"videos/{k}" for k in keys)])
    data_files = sorted(p.relative_to(root).as_posix() for p in (root / "data").glob("*/*.parquet"))
    problems += finite_problems(root, data_files, limit=None if thorough else 1)
    if (manifest is None or thorough) and not any(_under(p.path, ["meta"]) for p in problems):
        try:
            problems += decode_problems(root, info, keys, episodes, whole=thorough, limit=None if thorough else 1)
        except (OSError, KeyError, ValueError) as err:
            problems.append(Problem("meta/episodes", f"unreadable episode table ({err})"))
    return problems, manifest is not None


def _fix(root: Path, hub: bool) -> str:
    if hub:
        return f"Delete the downloaded copy {root} to fetch it again (or re-convert and push the dataset)"
    return "Re-convert the dataset"


def check_dataset(root: str | Path, *, video_keys: Iterable[str] | None = None, episodes: list[int] | None = None,
                  what: str = "dataset", hub: bool = False, warn: Callable[[str], None] | None = None) -> None:
    """Raise DatasetIntegrityError (one line: the first problem, how many more, the fix) unless the files a
    reader of `video_keys` and `episodes` opens are intact. Without a manifest, `warn` is told that the
    content could not be verified (default: a WARNING line on stderr)."""
    root = Path(root)
    problems, verified = dataset_problems(root, video_keys=video_keys, episodes=episodes)
    if problems:
        more = f" ({len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
        changed = " It was changed or damaged after conversion." if problems[0].changed else ""
        raise DatasetIntegrityError(f"{what}: {root / problems[0].path}: {problems[0].what}{more}.{changed} "
                                    f"{_fix(root, hub)}; `depth-wm verify {root}` lists every problem.")
    if not verified:
        (warn or (lambda m: print(m, file=sys.stderr)))(
            f"WARNING: {what} {root} has no {MANIFEST_FILE} (it was not written by `depth-wm convert`): its numbers "
            "are finite and every episode's video decodes at both ends, but its content could not be verified."
        )


# ----------------------------------------------------------------------------------------------- lerobot-train
def check_training_data(cfg) -> None:
    """lerobot-train's pre-flight for depth_lewm runs: the training dataset's files, before any step.

    A local dataset (`--dataset.root`, or a Hub dataset already downloaded there) is checked in place; a Hub
    dataset is downloaded first, the way LeRobotDataset downloads it, into the same folder it then trains
    from. A streamed Hub dataset is not on disk and is not checked (said on stderr)."""
    if getattr(cfg.policy, "type", None) != "depth_lewm":
        return
    data = cfg.dataset
    episodes = list(data.episodes) if data.episodes is not None else None
    root = Path(data.root) if data.root is not None else None
    hub = root is None or not (root / "meta" / "info.json").is_file()
    if hub:
        if data.streaming:
            print(f"WARNING: --dataset.repo_id={data.repo_id} is streamed from the Hub: its files are not on disk, "
                  "so their integrity is not checked before training.", file=sys.stderr)
            return
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        try:  # downloads what training reads, where it then reads it
            root = Path(LeRobotDataset(data.repo_id, root=data.root, episodes=episodes, revision=data.revision,
                                       video_backend=data.video_backend).root)
        except Exception:  # e.g. a damaged parquet file: check the download to say which
            try:
                root = Path(LeRobotDatasetMetadata(data.repo_id, root=data.root, revision=data.revision).root)
            except Exception:
                return  # offline, no such repo, ...: LeRobot's make_dataset reports it in its own words
    check_dataset(root, episodes=episodes, what=f"--dataset.repo_id={data.repo_id}", hub=hub)


# ----------------------------------------------------------------------------------------------- depth-wm verify
def configure_verify_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Check a LeRobotDataset thoroughly and list every problem: files that differ from what `depth-wm convert` "
        "wrote (its SHA-256 manifest, meta/depth_wm_manifest.json), missing or extra files, non-finite numbers in "
        "every data column, and video frames that do not decode (every frame of every episode). A dataset without "
        "a manifest gets the last two checks and a note that its content could not be verified. Exit status 0 "
        "when nothing is wrong, 1 otherwise."
    )
    parser.add_argument("dataset", metavar="DATASET", help="a LeRobotDataset folder, or a Hub dataset repo id [@REVISION]")


def _resolve(dataset: str) -> tuple[Path, bool]:
    """A local folder, or a Hub dataset downloaded (every file) as LeRobotDataset would."""
    path = Path(dataset).expanduser()
    if path.exists():
        if not (path / "meta" / "info.json").is_file():
            raise DatasetIntegrityError(f"{path}: no meta/info.json; this is not a LeRobotDataset folder.")
        return path.absolute(), False
    from lerobot_depth_wm.hub.access import check_repo_id, hub_errors

    repo_id, _, revision = dataset.partition("@")
    check_repo_id(repo_id)
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    with hub_errors("Downloading dataset", repo_id):
        meta = LeRobotDatasetMetadata(repo_id, revision=revision or None)
        meta._pull_from_repo(allow_patterns=None)  # every file (LeRobot's own download, same folder and revision)
    return Path(meta.root), True


def run_verify(args: argparse.Namespace) -> int:
    root, hub = _resolve(args.dataset)
    problems, verified = dataset_problems(root, thorough=True)
    n_files = len(_dataset_files(root))
    for p in problems:
        print(f"  {root / p.path}: {p.what}", file=sys.stderr)
    if problems and not verified:
        print(f"  (no {MANIFEST_FILE}: the content could not be checked against what was written, only for "
              "finite numbers and decodable video)", file=sys.stderr)
    if problems:
        raise DatasetIntegrityError(
            f"{root}: {len(problems)} problem(s) in {len({p.path for p in problems})} file(s), listed above. "
            f"{_fix(root, hub)}."
        )
    if verified:
        print(f"OK: {root}: {n_files} files match the manifest written by `depth-wm convert`, every number is finite "
              "and every frame decodes.")
    else:
        print(f"OK, but unverified: {root} has no {MANIFEST_FILE}, so its content cannot be checked against what was "
              f"written; its {n_files} files hold finite numbers and every frame decodes.")
    return 0


__all__ = ["MANIFEST_FILE", "DatasetIntegrityError", "Problem", "write_manifest", "load_manifest", "check_dataset",
           "dataset_problems", "check_training_data"]
