"""`robolog`: the project's documented folder format for real robot recordings (see docs/conversion.md).

    INPUT/<episode_id>/meta.json      {"fx","fy","cx","cy","width","height","depth_unit": "mm"|"m",
                                        "task": "...", optional "T_base_camera": [x,y,z,qx,qy,qz,qw]}
    INPUT/<episode_id>/frames.csv     header: t_ns,rgb,depth   (sensor stamp in ns, file names relative)
    INPUT/<episode_id>/rgb/...        8-bit RGB png or jpg
    INPUT/<episode_id>/depth/...      16-bit png in millimetres (0 = invalid) or .npy float32 metres
    INPUT/<episode_id>/odometry.csv   header: t_ns,x,y,z,qx,qy,qz,qw   (base pose in odom, FLU/ENU)
    INPUT/<episode_id>/commands.csv   optional, header: t_ns,v_x,v_y,w_z

File names in frames.csv are relative to the episode folder (e.g. `rgb/000000.png`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from dataset_conversion import depth as depth_io
from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import check_poses
from dataset_conversion.sources.base import EpisodeSpec, Intrinsics, RawEpisode, ReaderOptions

META_KEYS = ("fx", "fy", "cx", "cy", "width", "height", "depth_unit", "task")
FRAMES_HEADER = ["t_ns", "rgb", "depth"]
ODOMETRY_HEADER = ["t_ns", "x", "y", "z", "qx", "qy", "qz", "qw"]
COMMANDS_HEADER = ["t_ns", "v_x", "v_y", "w_z"]


def _is_episode(path: Path) -> bool:
    return (path / "meta.json").is_file()


def list_episodes(input_path: Path, options: ReaderOptions) -> list[EpisodeSpec]:
    """INPUT is one episode folder (holding meta.json) or a folder of episode folders."""
    input_path = Path(input_path)
    if not input_path.is_dir():
        raise ConversionError(f"{input_path}: not a folder. robolog INPUT is a folder of episode folders.")
    dirs = [input_path] if _is_episode(input_path) else sorted(p for p in input_path.iterdir() if _is_episode(p))
    if not dirs:
        raise ConversionError(
            f"{input_path}: no robolog episodes found (no <episode_id>/meta.json). See docs/conversion.md for the "
            "folder format."
        )
    specs = []
    for d in dirs:
        stamps, problem = _planning_stamps(d / "frames.csv")
        rate = 1e9 / float(np.median(np.diff(stamps))) if problem is None else None
        specs.append(EpisodeSpec(name=d.name, path=str(d), frames_hint=len(stamps), rate_hz=rate, rate_problem=problem))
    return specs


def _planning_stamps(path: Path) -> tuple[np.ndarray, str | None]:
    """Stamps of frames.csv for planning, and why they give no frame rate (open_episode fails on the same)."""
    try:
        stamps = _stamps([r[0] for r in _read_table(path, FRAMES_HEADER)], path)
    except (ConversionError, OSError, UnicodeDecodeError) as err:
        return np.zeros(0, dtype=np.int64), str(err)
    if len(stamps) < 2:
        return stamps, f"{path}: the episode has {len(stamps)} frame; at least 2 are needed (the action is t -> t+1)."
    return stamps, None


def _read_table(path: Path, header: list[str]) -> list[list[str]]:
    if not path.is_file():
        raise ConversionError(f"{path}: missing. Every robolog episode needs it (header: {','.join(header)}).")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or [c.strip() for c in rows[0]] != header:
        got = ",".join(rows[0]) if rows else "an empty file"
        raise ConversionError(f"{path}: header must be `{','.join(header)}`, got `{got}`.")
    body = [r for r in rows[1:] if r]
    for i, r in enumerate(body):
        if len(r) != len(header):
            raise ConversionError(f"{path}: row {i + 1} has {len(r)} columns, expected {len(header)} ({','.join(header)}).")
    return body


def _numeric_table(path: Path, header: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """A `t_ns,...` table -> (stamps (N,) int64 strictly increasing, values (N, C) float64)."""
    rows = _read_table(path, header)
    stamps = _stamps([r[0] for r in rows], path)
    try:
        values = np.array([[float(c) for c in r[1:]] for r in rows], dtype=np.float64).reshape(-1, len(header) - 1)
    except ValueError as err:
        raise ConversionError(f"{path}: non-numeric value ({err}).") from err
    return stamps, values


def _stamps(column: list[str], path: Path) -> np.ndarray:
    try:
        stamps = np.array([int(c) for c in column], dtype=np.int64)
    except ValueError as err:
        raise ConversionError(f"{path}: t_ns must be integer nanoseconds ({err}).") from err
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if len(bad):
        row = int(bad[0]) + 1
        raise ConversionError(
            f"{path}: stamps are not strictly increasing at data row {row + 1} ({stamps[row - 1]} then {stamps[row]} "
            "ns). Sort the rows by t_ns and remove duplicates."
        )
    return stamps


def _inside(root: Path, name: str, table: Path, row: int) -> Path:
    """A file named in frames.csv, refused when it leaves the episode folder (absolute, `..`, symlinked out)."""
    path = root / name
    if not path.resolve().is_relative_to(root.resolve()):
        raise ConversionError(
            f"{table}: data row {row + 1} names {name!r}, which lies outside the episode folder {root}. File names "
            "must be relative to the episode folder (e.g. rgb/000000.png)."
        )
    return path


def open_episode(spec: EpisodeSpec, options: ReaderOptions) -> RawEpisode:
    root = Path(spec.path)
    meta_path = root / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ConversionError(f"{meta_path}: cannot read meta.json ({err}).") from err
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise ConversionError(f"{meta_path}: missing keys {missing}; required: {list(META_KEYS)}.")
    unit = meta["depth_unit"]
    if unit not in ("mm", "m"):
        raise ConversionError(f"{meta_path}: depth_unit must be 'mm' or 'm', got {unit!r}.")
    width, height = int(meta["width"]), int(meta["height"])

    frames_path = root / "frames.csv"
    rows = _read_table(frames_path, FRAMES_HEADER)
    if not rows:
        raise ConversionError(f"{frames_path}: the episode has no frames. Remove the episode folder or record frames.")
    stamps = _stamps([r[0] for r in rows], frames_path)
    rgb_files = [_inside(root, r[1], frames_path, i) for i, r in enumerate(rows)]
    depth_files = [_inside(root, r[2], frames_path, i) for i, r in enumerate(rows)]
    for kind, files in (("rgb", rgb_files), ("depth", depth_files)):
        absent = [i for i, p in enumerate(files) if not p.is_file()]
        if absent:
            i = absent[0]
            raise ConversionError(
                f"{frames_path}: {len(absent)} of {len(files)} {kind} files listed are missing, first at frame {i} "
                f"({files[i]}). Count mismatch between frames.csv and {kind}/: fix the table or restore the files."
            )

    odom_ns, odom = _numeric_table(root / "odometry.csv", ODOMETRY_HEADER)
    if len(odom) == 0:
        raise ConversionError(f"{root / 'odometry.csv'}: no odometry rows; poses are needed for state and actions.")
    odom_poses = check_poses(odom, str(root / "odometry.csv"))

    cmd_ns = cmds = None
    if (root / "commands.csv").is_file():
        cmd_ns, table = _numeric_table(root / "commands.csv", COMMANDS_HEADER)
        cmds = table.astype(np.float32)

    T_bc = None
    if meta.get("T_base_camera") is not None:
        T_bc = check_poses(np.asarray([meta["T_base_camera"]], dtype=np.float64), f"{meta_path} T_base_camera")[0]

    def read_rgb(i: int) -> np.ndarray:
        img = depth_io.read_rgb(rgb_files[i])
        if img.shape[:2] != (height, width):
            raise ConversionError(
                f"{rgb_files[i]} (frame {i}): RGB is {img.shape[1]}x{img.shape[0]}, meta.json says {width}x{height}."
            )
        return img

    def read_depth(i: int) -> np.ndarray:
        p = depth_files[i]
        raw = depth_io.read_depth_npy(p) if p.suffix == ".npy" else depth_io.read_depth_png16(p)
        if raw.shape[:2] != (height, width):
            raise ConversionError(
                f"{p} (frame {i}): depth is {raw.shape[1]}x{raw.shape[0]}, expected {width}x{height} like the RGB. "
                "Register depth to the RGB camera before converting."
            )
        if p.suffix == ".npy" and unit != "m":
            raise ConversionError(f"{p} (frame {i}): .npy depth is float metres but meta.json says depth_unit 'mm'.")
        return depth_io.to_metres(raw, "m" if p.suffix == ".npy" else unit, f"{p} (frame {i})")

    return RawEpisode(
        name=spec.name,
        source_path=str(root),
        stamps_ns=stamps,
        read_rgb=read_rgb,
        read_depth=read_depth,
        odom_ns=odom_ns,
        odom_poses=odom_poses,
        intrinsics=Intrinsics(float(meta["fx"]), float(meta["fy"]), float(meta["cx"]), float(meta["cy"]), width, height),
        task=options.task or str(meta["task"]),
        frame_names=[str(p.relative_to(root)) for p in rgb_files],
        depth_source=f"robolog depth ({'16-bit PNG millimetres, 0 = invalid' if unit == 'mm' else '.npy float32 metres'})",
        cmd_ns=cmd_ns,
        cmds=cmds,
        T_body_camera=T_bc,
    )


def write_episode(
    out: Path,
    *,
    stamps_ns: np.ndarray,
    rgb: list[np.ndarray],
    depth_mm: list[np.ndarray],
    odom_ns: np.ndarray,
    odom_poses: np.ndarray,
    intrinsics: Intrinsics,
    task: str,
    commands: tuple[np.ndarray, np.ndarray] | None = None,
    T_base_camera: list[float] | None = None,
) -> None:
    """Write one episode in the robolog layout (used by the synthetic renderer and by tests)."""
    import cv2

    (out / "rgb").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)
    meta = {"fx": intrinsics.fx, "fy": intrinsics.fy, "cx": intrinsics.cx, "cy": intrinsics.cy,
            "width": intrinsics.width, "height": intrinsics.height, "depth_unit": "mm", "task": task}
    if T_base_camera is not None:
        meta["T_base_camera"] = [float(v) for v in T_base_camera]
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    with (out / "frames.csv").open("w") as f:
        f.write(",".join(FRAMES_HEADER) + "\n")
        for i, (t, im, d) in enumerate(zip(stamps_ns, rgb, depth_mm, strict=True)):
            cv2.imwrite(str(out / "rgb" / f"{i:06d}.png"), cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(out / "depth" / f"{i:06d}.png"), d.astype(np.uint16))
            f.write(f"{int(t)},rgb/{i:06d}.png,depth/{i:06d}.png\n")
    with (out / "odometry.csv").open("w") as f:
        f.write(",".join(ODOMETRY_HEADER) + "\n")
        for t, p in zip(odom_ns, odom_poses, strict=True):
            f.write(f"{int(t)}," + ",".join(f"{v:.9g}" for v in p) + "\n")
    if commands is not None:
        with (out / "commands.csv").open("w") as f:
            f.write(",".join(COMMANDS_HEADER) + "\n")
            for t, c in zip(*commands, strict=True):
                f.write(f"{int(t)}," + ",".join(f"{v:.9g}" for v in c) + "\n")
