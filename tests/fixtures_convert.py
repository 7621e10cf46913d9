"""Source fixtures for the converter tests, written here in each source's exact on-disk format.

They do not use the package's own writers, so a reader bug cannot hide behind a matching writer bug.
The robot moves on a circle (v = 0.5 m/s, yaw rate 0.2 rad/s, 10 Hz) so the expected actions are known;
depth is a ramp over 0.3-3 m with a block of 0.2-0.9 m (the model's band) and a few invalid pixels.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

V, W_Z, FPS = 0.5, 0.2, 10
T0_NS = 1_650_000_000_000_000_000


def circle_poses(n: int, dt: float = 1 / FPS, v: float = V, w: float = W_Z, yaw0: float = 0.0) -> np.ndarray:
    """(n, 7) FLU poses of a unicycle on a circle (exact integration): x y z qx qy qz qw."""
    t = np.arange(n) * dt
    yaw = yaw0 + w * t
    if abs(w) < 1e-12:
        x, y = v * t * math.cos(yaw0), v * t * math.sin(yaw0)
    else:
        x = v / w * (np.sin(yaw) - math.sin(yaw0))
        y = -v / w * (np.cos(yaw) - math.cos(yaw0))
    return np.stack([x, y, np.zeros(n), np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)


def frame_images(i: int, h: int, w: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (h, w, 3) uint8, depth metres (h, w) float32 with 0 = invalid) for frame i."""
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack([(xx * 7 + i * 5) % 256, (yy * 5 + seed * 40) % 256, ((xx + yy) * 3 + i) % 256], -1).astype(np.uint8)
    depth = (0.3 + 2.7 * yy / max(h - 1, 1) + 0.01 * i).astype(np.float32)
    depth[h // 4 : h // 2, w // 4 : w // 2] = np.float32(0.2 + 0.7 * ((xx[h // 4 : h // 2, w // 4 : w // 2] % 7) / 6))
    depth[::7, ::5] = 0.0  # invalid pixels
    return rgb, depth


def write_robolog_episode(root: Path, n: int = 12, h: int = 32, w: int = 40, seed: int = 0, *,
                          depth_kind: str = "png", commands: bool = True, T_base_camera=None,
                          gap_after: int | None = None) -> Path:
    """One robolog episode folder with n frames at 10 Hz (+1 ms jitter), odometry at 20 Hz.

    gap_after: frames after this index are recorded 1 s later (a camera pause)."""
    root.mkdir(parents=True)
    (root / "rgb").mkdir()
    (root / "depth").mkdir()
    meta = {"fx": w / 2, "fy": w / 2, "cx": w / 2, "cy": h / 2, "width": w, "height": h,
            "depth_unit": "mm" if depth_kind == "png" else "m", "task": "weed rows"}
    if T_base_camera is not None:
        meta["T_base_camera"] = list(T_base_camera)
    (root / "meta.json").write_text(json.dumps(meta))
    rows = ["t_ns,rgb,depth"]
    for i in range(n):
        rgb, depth = frame_images(i, h, w, seed)
        cv2.imwrite(str(root / "rgb" / f"{i:04d}.png"), rgb[..., ::-1])
        if depth_kind == "png":
            cv2.imwrite(str(root / "depth" / f"{i:04d}.png"), np.rint(depth * 1000).astype(np.uint16))
            dname = f"depth/{i:04d}.png"
        else:
            np.save(root / "depth" / f"{i:04d}.npy", np.where(depth > 0, depth, np.nan).astype(np.float32))
            dname = f"depth/{i:04d}.npy"
        t = T0_NS + i * 100_000_000 + (1_000_000 if i % 2 else 0)
        t += 1_000_000_000 if gap_after is not None and i > gap_after else 0
        rows.append(f"{t},rgb/{i:04d}.png,{dname}")
    (root / "frames.csv").write_text("\n".join(rows) + "\n")
    odo = circle_poses(2 * n + 4 + (20 if gap_after is not None else 0), dt=0.05)
    lines = ["t_ns,x,y,z,qx,qy,qz,qw"] + [
        f"{T0_NS + k * 50_000_000}," + ",".join(repr(float(v)) for v in p) for k, p in enumerate(odo)]
    (root / "odometry.csv").write_text("\n".join(lines) + "\n")
    if commands:
        cmd = ["t_ns,v_x,v_y,w_z"] + [f"{T0_NS + k * 100_000_000},{V},0.0,{W_Z}" for k in range(n)]
        (root / "commands.csv").write_text("\n".join(cmd) + "\n")
    return root


def write_robolog(root: Path, n_episodes: int = 2, **kwargs) -> Path:
    root.mkdir(parents=True)
    for e in range(n_episodes):
        write_robolog_episode(root / f"ep{e:02d}", seed=e, **kwargs)
    return root


def converted_robolog(folder: Path, n_episodes: int = 2, n: int = 12) -> Path:
    """A dataset written by `depth-wm convert` (so with its manifest) from a robolog of `n_episodes` x `n` frames
    (one frame per episode goes to the last action): `folder`/field."""
    from dataset_conversion.convert import convert

    logs = write_robolog(folder / "log", n_episodes=n_episodes, n=n)
    root = folder / "field"
    convert("robolog", logs, "local/field", root, image_size=32, workers=1, progress=False)
    return root


def ned_from_flu(poses_flu: np.ndarray) -> np.ndarray:
    """FLU poses -> NED poses (T_ned = F T_flu F, F = diag(1, -1, -1)), written independently of the package."""
    out = poses_flu.copy()
    out[:, 1] *= -1
    out[:, 2] *= -1
    out[:, 4] *= -1
    out[:, 5] *= -1
    return out


def write_tartanground_trajectory(traj: Path, n: int = 10, size: int = 48, camera: str = "lcam_front",
                                  w: float = W_Z, sky: bool = True) -> Path:
    """A TartanGround trajectory folder: RGB PNGs, float32-in-RGBA depth PNGs, NED pose file."""
    (traj / f"image_{camera}").mkdir(parents=True)
    (traj / f"depth_{camera}").mkdir()
    for i in range(n):
        rgb, depth = frame_images(i, size, size)
        depth = np.where(depth > 0, depth, 0.5).astype("<f4")  # TartanGround has no invalid pixels...
        if sky:
            depth[:3] = 1.0e4  # ...but sky at ~1e4 m
        cv2.imwrite(str(traj / f"image_{camera}" / f"{i:06d}_{camera}.png"), rgb[..., ::-1])
        cv2.imwrite(str(traj / f"depth_{camera}" / f"{i:06d}_{camera}_depth.png"), depth[..., None].view(np.uint8))
    np.savetxt(traj / f"pose_{camera}.txt", ned_from_flu(circle_poses(n, w=w)))
    return traj


# ----------------------------------------------------------------------------------------------- ROS bags
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def ros_messages(ts, n: int, h: int = 24, w: int = 32, *, depth_offset_ns: int = 0, skip_depth=(),
                 gap_after: int | None = None, rgb_encoding: str = "rgb8"):
    """(topic, msgtype, log_ns, message) tuples: rgb Image, depth Image 16UC1, Odometry at 20 Hz, Twist, CameraInfo."""
    M = ts.types
    Time, Header = M["builtin_interfaces/msg/Time"], M["std_msgs/msg/Header"]
    msgs = []

    def header(t_ns, frame="cam"):
        return Header(stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    frame_ns = [T0_NS + i * 100_000_000 + (2_000_000_000 if gap_after is not None and i > gap_after else 0)
                for i in range(n)]
    for i, t in enumerate(frame_ns):
        rgb, depth = frame_images(i, h, w)
        data = rgb if rgb_encoding == "rgb8" else rgb[..., ::-1]
        img = M["sensor_msgs/msg/Image"](header=header(t), height=h, width=w, encoding=rgb_encoding, is_bigendian=0,
                                         step=w * 3, data=np.ascontiguousarray(data).reshape(-1))
        msgs.append(("/cam/color", "sensor_msgs/msg/Image", t + 5_000_000, img))
        if i not in skip_depth:
            mm = np.rint(depth * 1000).astype("<u2")
            dimg = M["sensor_msgs/msg/Image"](header=header(t + depth_offset_ns), height=h, width=w, encoding="16UC1",
                                              is_bigendian=0, step=w * 2, data=mm.view(np.uint8).reshape(-1))
            msgs.append(("/cam/depth", "sensor_msgs/msg/Image", t + 6_000_000, dimg))
        msgs.append(("/cmd_vel", "geometry_msgs/msg/Twist", t, M["geometry_msgs/msg/Twist"](
            linear=M["geometry_msgs/msg/Vector3"](x=V, y=0.0, z=0.0), angular=M["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=W_Z))))
    end = frame_ns[-1] + 200_000_000
    k_max = (end - T0_NS) // 50_000_000
    poses = circle_poses(int(k_max) + 1, dt=0.05)
    P, Q = M["geometry_msgs/msg/Point"], M["geometry_msgs/msg/Quaternion"]
    for k, p in enumerate(poses):
        t = T0_NS + k * 50_000_000
        pose = M["geometry_msgs/msg/PoseWithCovariance"](pose=M["geometry_msgs/msg/Pose"](
            position=P(x=p[0], y=p[1], z=p[2]), orientation=Q(x=p[3], y=p[4], z=p[5], w=p[6])), covariance=np.zeros(36))
        twist = M["geometry_msgs/msg/TwistWithCovariance"](twist=M["geometry_msgs/msg/Twist"](
            linear=M["geometry_msgs/msg/Vector3"](x=V, y=0.0, z=0.0), angular=M["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=W_Z)),
            covariance=np.zeros(36))
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t + 1_000_000, M["nav_msgs/msg/Odometry"](
            header=header(t, "odom"), child_frame_id="base_link", pose=pose, twist=twist)))
    info = M["sensor_msgs/msg/CameraInfo"](
        header=header(frame_ns[0]), height=h, width=w, distortion_model="plumb_bob", d=np.zeros(5),
        k=np.array([w / 2, 0, w / 2, 0, w / 2, h / 2, 0, 0, 1], dtype=np.float64), r=np.eye(3).reshape(-1),
        p=np.zeros(12), binning_x=0, binning_y=0,
        roi=M["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    msgs.append(("/cam/camera_info", "sensor_msgs/msg/CameraInfo", frame_ns[0], info))
    return sorted(msgs, key=lambda m: m[2])


def write_bag(path: Path, kind: str, n: int = 12, **kwargs) -> Path:
    """Write a bag with rosbags' own writers: kind "ros1" (.bag), "sqlite3" or "mcap" (ROS 2 folders)."""
    ts = _typestore()
    msgs = ros_messages(ts, n, **kwargs)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        with Writer(path) as writer:
            conns = {}
            for topic, msgtype, t, msg in msgs:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
                writer.write(conns[topic], t, ts.serialize_ros1(msg, msgtype))
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[kind]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, t, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
    return path


ROS_TOPICS = dict(rgb_topic="/cam/color", depth_topic="/cam/depth", odom_topic="/odom",
                  cmd_topic="/cmd_vel", camera_info_topic="/cam/camera_info")


# ----------------------------------------------------------------------------------------------- checks
CONTRACT = {
    "observation.state": ((7,), "float32"),
    "action": ((3,), "float32"),
    "delta_pose": ((6,), "float32"),
}


def load(root: Path, repo_id: str = "local/x", **kwargs):
    """Open a converted dataset with stock LeRobotDataset (PyAV decoding, no Hub access)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(repo_id, root=root, video_backend="pyav", **kwargs)


def assert_contract(root: Path, size: int, repo_id: str = "local/x"):
    """Every key, shape and dtype of the dataset contract, read back through LeRobotDataset. Returns the dataset."""
    import torch

    ds = load(root, repo_id)
    feats = ds.meta.features
    assert feats["observation.images.rgb"]["dtype"] == "video"
    assert tuple(feats["observation.images.rgb"]["shape"]) == (size, size, 3)
    assert feats["observation.images.depth"]["info"]["is_depth_map"] is True
    assert tuple(feats["observation.images.depth"]["shape"]) == (size, size, 1)
    item = ds[len(ds) // 2]
    assert item["observation.images.rgb"].shape == (3, size, size) and item["observation.images.rgb"].dtype == torch.float32
    assert item["observation.images.depth"].shape == (1, size, size) and item["observation.images.depth"].dtype == torch.float32
    for key, (shape, dtype) in CONTRACT.items():
        assert tuple(item[key].shape) == shape and str(item[key].dtype) == f"torch.{dtype}", key
    assert item["source_stamp_ns"].dtype == torch.int64
    assert isinstance(item["task"], str) and item["task"]
    conv = json.loads((Path(root) / "meta" / "conversion.json").read_text())
    assert conv["episodes"] and all("intrinsics" in e for e in conv["episodes"])
    assert conv["depth"]["invalid"].startswith("0")
    return ds
