"""`tartanground`: TartanGround trajectories (and the TartanAir v1 layout), one episode per trajectory.

TartanGround: `<root>/<Env>/Data_{omni,diff,anymal}/P<xxxx>/` with, for camera C (default `lcam_front`):
    image_C/000000_C.png        RGB (cv2 reads BGR)
    depth_C/000000_C_depth.png  float32 metres packed into a 4-channel uint8 PNG; sky ~1e4 m
    pose_C.txt                  `tx ty tz qx qy qz qw` per frame, NED world, NED camera body
TartanAir v1: `image_left/*.png`, `depth_left/*_depth.npy` (float32 metres), `pose_left.txt` (NED), 640x480.
Both are 10 Hz without a timestamp file (t_i = i * 0.1 s) and a 90 degree pinhole: fx = fy = W / 2, cx = W / 2,
cy = H / 2. INPUT may be a trajectory, a `Data_*` folder, an environment or the dataset root.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataset_conversion import depth as depth_io
from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import check_poses, ned_to_flu
from dataset_conversion.sources.base import EpisodeSpec, Intrinsics, RawEpisode, ReaderOptions

DEFAULT_CAMERA = "lcam_front"
FPS = 10
PERIOD_NS = 100_000_000


def _layout(traj: Path, camera: str) -> tuple[Path, Path, Path, str] | None:
    """(image dir, depth dir, pose file, depth kind) of a trajectory folder, or None if it is not one."""
    if (traj / f"image_{camera}").is_dir():
        return traj / f"image_{camera}", traj / f"depth_{camera}", traj / f"pose_{camera}.txt", "png"
    if camera == DEFAULT_CAMERA and (traj / "image_left").is_dir():  # TartanAir v1
        return traj / "image_left", traj / "depth_left", traj / "pose_left.txt", "npy"
    return None


def list_episodes(input_path: Path, options: ReaderOptions) -> list[EpisodeSpec]:
    camera = options.camera or DEFAULT_CAMERA
    input_path = Path(input_path)
    if not input_path.is_dir():
        raise ConversionError(f"{input_path}: not a folder. Pass a trajectory, Data_* folder, environment or root.")
    trajs = [input_path] if _layout(input_path, camera) else sorted(
        p.parent for p in input_path.rglob(f"image_{camera}") if p.is_dir()
    )
    if not trajs and camera == DEFAULT_CAMERA:
        trajs = sorted(p.parent for p in input_path.rglob("image_left") if p.is_dir())
    if not trajs:
        cams = sorted({p.name.removeprefix("image_") for p in input_path.rglob("image_*") if p.is_dir()})
        hint = f" Cameras present: {cams}; pick one with --camera." if cams else ""
        raise ConversionError(f"{input_path}: no trajectory with image_{camera}/ found.{hint}")
    specs = []
    for t in trajs:
        image_dir = _layout(t, camera)[0]
        name = "/".join(t.relative_to(input_path).parts) if t != input_path else t.name
        specs.append(EpisodeSpec(name=name or t.name, path=str(t), frames_hint=sum(1 for _ in image_dir.glob("*.png")),
                                 rate_hz=float(FPS)))
    return specs


def _read_poses(path: Path) -> np.ndarray:
    if not path.is_file():
        raise ConversionError(f"{path}: pose file missing; every trajectory needs one line per frame.")
    try:
        poses = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise ConversionError(f"{path}: cannot parse poses ({err}); expected `tx ty tz qx qy qz qw` per line.") from err
    return check_poses(poses, str(path))


def open_episode(spec: EpisodeSpec, options: ReaderOptions) -> RawEpisode:
    camera = options.camera or DEFAULT_CAMERA
    traj = Path(spec.path)
    image_dir, depth_dir, pose_file, kind = _layout(traj, camera)
    images = sorted(image_dir.glob("*.png"))
    depths = sorted(depth_dir.glob("*_depth.png" if kind == "png" else "*_depth.npy")) if depth_dir.is_dir() else []
    poses_ned = _read_poses(pose_file)
    if not images:
        raise ConversionError(f"{image_dir}: no images; the trajectory is empty.")
    if not (len(images) == len(depths) == len(poses_ned)):
        raise ConversionError(
            f"{traj}: count mismatch: {len(images)} images in {image_dir.name}/, {len(depths)} depth maps in "
            f"{depth_dir.name}/, {len(poses_ned)} poses in {pose_file.name}. Re-download or trim to a common length."
        )
    first = depth_io.read_rgb(images[0])
    height, width = first.shape[:2]

    def read_rgb(i: int) -> np.ndarray:
        img = depth_io.read_rgb(images[i])
        if img.shape[:2] != (height, width):
            raise ConversionError(f"{images[i]} (frame {i}): size {img.shape[1]}x{img.shape[0]} != {width}x{height}.")
        return img

    def read_depth(i: int) -> np.ndarray:
        p = depths[i]
        raw = depth_io.read_tartan_depth_png(p) if kind == "png" else depth_io.read_depth_npy(p)
        if raw.shape[:2] != (height, width):
            raise ConversionError(
                f"{p} (frame {i}): depth is {raw.shape[1]}x{raw.shape[0]}, the RGB is {width}x{height}."
            )
        return depth_io.to_metres(raw, "m", f"{p} (frame {i})")

    stamps = np.arange(len(images), dtype=np.int64) * PERIOD_NS
    env = traj.parent.parent.name if traj.parent.name.startswith("Data_") else traj.parent.name
    platform = traj.parent.name.removeprefix("Data_") if traj.parent.name.startswith("Data_") else "unknown"
    return RawEpisode(
        name=spec.name,
        source_path=str(traj),
        stamps_ns=stamps,
        read_rgb=read_rgb,
        read_depth=read_depth,
        odom_ns=stamps,
        odom_poses=ned_to_flu(poses_ned),
        intrinsics=Intrinsics(width / 2, width / 2, width / 2, height / 2, width, height),
        task=options.task or f"drive through {env} ({platform})",
        frame_names=[p.name for p in images],
        depth_source="TartanGround float32 metres (z-depth, sky ~1e4 m)" if kind == "png" else "TartanAir .npy metres",
    )


def write_trajectory(traj: Path, camera: str, rgb: list[np.ndarray], depth_m: list[np.ndarray], poses_ned: np.ndarray) -> None:
    """Write one trajectory in the TartanGround layout (used by the synthetic renderer and by tests)."""
    import cv2

    (traj / f"image_{camera}").mkdir(parents=True, exist_ok=True)
    (traj / f"depth_{camera}").mkdir(exist_ok=True)
    for i, (im, d) in enumerate(zip(rgb, depth_m, strict=True)):
        cv2.imwrite(str(traj / f"image_{camera}" / f"{i:06d}_{camera}.png"), cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
        depth_io.write_tartan_depth_png(traj / f"depth_{camera}" / f"{i:06d}_{camera}_depth.png", d)
    np.savetxt(traj / f"pose_{camera}.txt", poses_ned, fmt="%.9f")
