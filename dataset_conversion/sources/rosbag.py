"""`rosbag`: ROS 1 `.bag` files, ROS 2 bag folders (sqlite3 or MCAP) and bare `.mcap` files, without ROS.

Read with `rosbags.highlevel.AnyReader`; one episode per bag (split later at gaps, see convert.py).
Topics come from flags (`--rgb-topic`, `--depth-topic`, `--odom-topic`, optional `--cmd-topic`,
`--camera-info-topic`) or a YAML topic map (`--topics spot` -> configs/topics/spot.yaml, or a path).

Synchronisation: header stamps (log time only for headerless messages such as Twist); RGB is the master
clock; depth = the nearest depth message within half an RGB period (else the frame is dropped); odometry is
interpolated by the converter (linear + slerp); commands are held (zero-order, with a timeout).
Decoders: sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8, 16UC1/mono16, 32FC1; `step` row padding and
`is_bigendian` honoured), sensor_msgs/CompressedImage (jpeg/png, e.g. "rgb8; jpeg compressed bgr8",
"16UC1; png compressed") and compressed_depth_image_transport ("16UC1; compressedDepth", "32FC1; ...").
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import yaml

from dataset_conversion import depth as depth_io
from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import check_poses
from dataset_conversion.sources.base import EpisodeSpec, Intrinsics, RawEpisode, ReaderOptions

TOPIC_KEYS = ("rgb_topic", "depth_topic", "odom_topic", "cmd_topic", "camera_info_topic")
REQUIRED_TOPICS = ("rgb_topic", "depth_topic", "odom_topic")
TOPIC_MAP_DIR = Path(__file__).resolve().parents[2] / "configs" / "topics"
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOM_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
CMD_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")


# ----------------------------------------------------------------------------------------------- decoding
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3,
             "16uc1": 1, "mono16": 1, "32fc1": 1}
_DTYPES = {"16uc1": np.uint16, "mono16": np.uint16, "32fc1": np.float32}


def decode_image(msg, where: str) -> tuple[np.ndarray, str]:
    """sensor_msgs/Image -> (array (H, W[, C]) as the encoding stores it, encoding lower-case)."""
    enc = msg.encoding.lower()
    if enc not in _CHANNELS:
        raise ConversionError(f"{where}: unsupported Image encoding {msg.encoding!r}; supported: {sorted(_CHANNELS)}.")
    dtype = np.dtype(_DTYPES.get(enc, np.uint8)).newbyteorder(">" if msg.is_bigendian else "<")
    ch = _CHANNELS[enc]
    row_bytes = msg.width * ch * dtype.itemsize
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data.tobytes(), np.uint8)
    if msg.step < row_bytes or len(data) < msg.step * msg.height:
        raise ConversionError(
            f"{where}: Image data is truncated or inconsistent ({len(data)} bytes, step {msg.step}, "
            f"{msg.height} rows of {row_bytes} bytes for {msg.width}x{msg.height} {msg.encoding})."
        )
    rows = data[: msg.step * msg.height].reshape(msg.height, msg.step)[:, :row_bytes]  # drop row padding
    arr = np.ascontiguousarray(rows).view(dtype).reshape(msg.height, msg.width, ch).astype(dtype.newbyteorder("="))
    return (arr[..., 0] if ch == 1 else arr), enc


def decode_compressed(msg, where: str) -> tuple[np.ndarray, str]:
    """sensor_msgs/CompressedImage -> (array, encoding of the original image, e.g. "rgb8", "16uc1")."""
    fmt = (msg.format or "").strip()
    data = bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data.tobytes()
    if "compresseddepth" in fmt.lower():
        arr, unit = depth_io.decode_compressed_depth(data, fmt, where)
        return arr, "16uc1" if unit == "mm" else "32fc1"
    if fmt.lower().startswith("qoi"):
        raise ConversionError(f"{where}: QOI-compressed images ({fmt!r}) are not supported; record raw or jpeg/png.")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConversionError(f"{where}: CompressedImage ({fmt!r}) could not be decoded as JPEG/PNG.")
    original = fmt.split(";")[0].strip().lower() if ";" in fmt else ""
    if img.ndim == 3:  # OpenCV decodes colour as BGR(A) whatever the original channel order was
        code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        return cv2.cvtColor(img, code), "rgb8"
    if img.dtype == np.uint16:
        return img, "16uc1"
    return img, original if original in ("mono8", "8uc1") else "mono8"


def image_to_rgb(arr: np.ndarray, enc: str, where: str) -> np.ndarray:
    """Decoded image -> (H, W, 3) uint8 RGB."""
    if enc in ("rgb8", "8uc3"):
        return arr
    if enc == "bgr8":
        return arr[..., ::-1].copy()
    if enc == "rgba8":
        return arr[..., :3].copy()
    if enc == "bgra8":
        return arr[..., 2::-1].copy()
    if enc in ("mono8", "8uc1"):
        return np.repeat(arr[..., None], 3, axis=2)
    raise ConversionError(f"{where}: {enc} is not a colour/grey 8-bit image; is --rgb-topic a depth topic?")


def image_to_depth_m(arr: np.ndarray, enc: str, where: str) -> np.ndarray:
    """Decoded depth image -> (H, W) float32 metres, 0 = invalid (REP 118 units)."""
    if enc in ("16uc1", "mono16"):
        return depth_io.to_metres(arr, "mm", where)
    if enc == "32fc1":
        return depth_io.to_metres(arr, "m", where)
    raise ConversionError(f"{where}: depth must be 16UC1 (mm) or 32FC1 (m), got {enc}; is --depth-topic an RGB topic?")


def decode_any(msg, msgtype: str, where: str) -> tuple[np.ndarray, str]:
    if msgtype == "sensor_msgs/msg/Image":
        return decode_image(msg, where)
    if msgtype == "sensor_msgs/msg/CompressedImage":
        return decode_compressed(msg, where)
    raise ConversionError(f"{where}: {msgtype} is not an image message ({IMAGE_TYPES}).")


def stamp_ns(msg, log_ns: int) -> int:
    """Header stamp in ns; the log time for headerless messages (or an unset stamp)."""
    header = getattr(msg, "header", None)
    if header is None:
        return int(log_ns)
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else int(log_ns)


# ----------------------------------------------------------------------------------------------- topics
def resolve_topics(options: ReaderOptions) -> dict[str, str | None]:
    """Merge a YAML topic map (name under configs/topics/ or a path) with explicit flags (flags win)."""
    topics: dict[str, str | None] = dict.fromkeys(TOPIC_KEYS)
    topic_map = options.topic_map
    if topic_map:
        path = Path(topic_map)
        if not path.is_file():
            path = TOPIC_MAP_DIR / f"{topic_map}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in TOPIC_MAP_DIR.glob("*.yaml")) if TOPIC_MAP_DIR.is_dir() else []
            raise ConversionError(f"--topics {topic_map}: no such file or topic map (known maps: {known}).")
        data = yaml.safe_load(path.read_text()) or {}
        unknown = set(data) - set(TOPIC_KEYS)
        if unknown:
            raise ConversionError(f"{path}: unknown keys {sorted(unknown)}; allowed: {list(TOPIC_KEYS)}.")
        topics.update(data)
    for key in TOPIC_KEYS:
        if getattr(options, key):
            topics[key] = getattr(options, key)
    return topics


def _bags(input_path: Path) -> list[Path]:
    if input_path.is_file():
        if input_path.suffix not in (".bag", ".mcap", ".db3"):
            raise ConversionError(f"{input_path}: not a ROS bag (.bag, .mcap, or a ROS 2 bag folder).")
        return [input_path.parent if input_path.suffix == ".db3" else input_path]
    if (input_path / "metadata.yaml").is_file():
        return [input_path]
    found = sorted(
        {p for p in input_path.glob("*.bag")} | {p for p in input_path.glob("*.mcap")}
        | {p.parent for p in input_path.glob("*/metadata.yaml")}
    )
    if not found:
        raise ConversionError(f"{input_path}: no .bag, .mcap or ROS 2 bag folder (metadata.yaml) found.")
    return found


def _open_reader(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # rosbags raises several unrelated types for unreadable bags
        raise ConversionError(f"{path}: cannot open the bag ({type(err).__name__}: {err}).") from err
    return reader


def _connections(reader, topics: dict, path: Path) -> dict:
    existing = {c.topic: c.msgtype for c in reader.connections}
    listing = "\n".join(f"  {t} ({m})" for t, m in sorted(existing.items()))
    missing = [k.replace("_topic", "") for k in REQUIRED_TOPICS if not topics.get(k)]
    if missing:
        raise ConversionError(
            f"{path}: no topic given for {', '.join(missing)}. Pass " + " ".join(f"--{m}-topic" for m in missing) + " or "
            f"--topics MAP. Topics in the bag:\n{listing}"
        )
    conns = {}
    for key in TOPIC_KEYS:
        topic = topics.get(key)
        if not topic:
            continue
        matches = [c for c in reader.connections if c.topic == topic]
        if not matches:
            raise ConversionError(f"{path}: topic {topic!r} ({key.replace('_', ' ')}) is not in the bag. Topics in the bag:\n{listing}")
        allowed = {"rgb_topic": IMAGE_TYPES, "depth_topic": IMAGE_TYPES, "odom_topic": ODOM_TYPES,
                   "cmd_topic": CMD_TYPES, "camera_info_topic": ("sensor_msgs/msg/CameraInfo",)}[key]
        if matches[0].msgtype not in allowed:
            raise ConversionError(f"{path}: {topic} is {matches[0].msgtype}; {key.replace('_', ' ')} needs one of {allowed}.")
        conns[key] = matches
    return conns


def list_episodes(input_path: Path, options: ReaderOptions) -> list[EpisodeSpec]:
    input_path = Path(input_path)
    topics = resolve_topics(options)
    specs = []
    for bag in _bags(input_path):
        reader = _open_reader(bag)
        try:
            conns = _connections(reader, topics, bag)
            log_ns = np.array([t for _, t, _ in reader.messages(connections=conns["rgb_topic"])], dtype=np.int64)
        finally:
            reader.close()
        rate = 1e9 / float(np.median(np.diff(log_ns))) if len(log_ns) > 1 else None
        specs.append(EpisodeSpec(name=bag.stem if bag.is_file() else bag.name, path=str(bag), frames_hint=len(log_ns),
                                 rate_hz=rate, extra=tuple(sorted((k, v) for k, v in topics.items() if v))))
    return specs


def _pose_of(msg, msgtype: str) -> list[float]:
    pose = msg.pose.pose if msgtype in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped") else msg.pose
    p, q = pose.position, pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def open_episode(spec: EpisodeSpec, options: ReaderOptions) -> RawEpisode:
    path = Path(spec.path)
    topics = dict(spec.extra)
    reader = _open_reader(path)
    try:
        conns = _connections(reader, topics, path)
        wanted = [c for cs in conns.values() for c in cs]
        role = {c.id: k for k, cs in conns.items() for c in cs}
        rgb_log, rgb_ns, depth_log, depth_ns = [], [], [], []
        odom_ns, odom, cmd_ns, cmds = [], [], [], []
        info = None
        for conn, log_ns, raw in reader.messages(connections=wanted):
            key = role[conn.id]
            where = f"{path} {conn.topic} @ {log_ns} ns"
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as err:
                raise ConversionError(f"{where}: cannot deserialize {conn.msgtype} ({err}).") from err
            t = stamp_ns(msg, log_ns)
            if key == "rgb_topic":
                rgb_log.append(log_ns), rgb_ns.append(t)
            elif key == "depth_topic":
                depth_log.append(log_ns), depth_ns.append(t)
            elif key == "odom_topic":
                odom_ns.append(t), odom.append(_pose_of(msg, conn.msgtype))
            elif key == "cmd_topic":
                tw = msg.twist if conn.msgtype.endswith("TwistStamped") else msg
                cmd_ns.append(t), cmds.append([tw.linear.x, tw.linear.y, tw.angular.z])
            elif key == "camera_info_topic" and info is None:
                info = msg
    except BaseException:
        reader.close()
        raise
    if not rgb_ns:
        reader.close()
        raise ConversionError(f"{path}: no messages on the RGB topic {topics['rgb_topic']!r}.")
    if not odom_ns:
        reader.close()
        raise ConversionError(f"{path}: no messages on the odometry topic {topics['odom_topic']!r}; poses are required.")

    # RGB master clock: sort by header stamp, drop duplicates.
    rgb_ns, rgb_log = np.asarray(rgb_ns, np.int64), np.asarray(rgb_log, np.int64)
    order = np.argsort(rgb_ns, kind="stable")
    rgb_ns, rgb_log = rgb_ns[order], rgb_log[order]
    keep = np.r_[True, np.diff(rgb_ns) > 0]
    dropped = {"duplicate RGB stamp": int((~keep).sum())} if (~keep).any() else {}
    rgb_ns, rgb_log = rgb_ns[keep], rgb_log[keep]
    half_period = 0.5 * float(np.median(np.diff(rgb_ns))) if len(rgb_ns) > 1 else 5e7
    depth_ns, depth_log = np.asarray(depth_ns, np.int64), np.asarray(depth_log, np.int64)
    if len(depth_ns) == 0:
        reader.close()
        raise ConversionError(f"{path}: no messages on the depth topic {topics['depth_topic']!r}.")
    d_order = np.argsort(depth_ns, kind="stable")
    depth_ns, depth_log = depth_ns[d_order], depth_log[d_order]
    j = np.clip(np.searchsorted(depth_ns, rgb_ns), 1, max(len(depth_ns) - 1, 1)) if len(depth_ns) > 1 else np.zeros(len(rgb_ns), int)
    if len(depth_ns) > 1:
        j = np.where(np.abs(depth_ns[j - 1] - rgb_ns) <= np.abs(depth_ns[j] - rgb_ns), j - 1, j)
    matched = np.abs(depth_ns[j] - rgb_ns) <= half_period
    if (~matched).any():
        dropped["no depth within half an RGB period"] = int((~matched).sum())
    rgb_ns, rgb_log, depth_pick = rgb_ns[matched], rgb_log[matched], depth_log[j[matched]]
    if len(rgb_ns) == 0:
        reader.close()
        raise ConversionError(
            f"{path}: no RGB frame has a depth message within half a period ({half_period / 1e6:.1f} ms); "
            "check that both topics use the same clock in their header stamps."
        )
    o_order = np.argsort(odom_ns, kind="stable")
    odom_ns_arr = np.asarray(odom_ns, np.int64)[o_order]
    odom_arr = check_poses(np.asarray(odom, np.float64)[o_order], f"{path} {topics['odom_topic']}")
    keep_o = np.r_[True, np.diff(odom_ns_arr) > 0]

    def fetch(conn_key: str, log_ns: int, i: int):
        for conn, t, raw in reader.messages(connections=conns[conn_key], start=int(log_ns), stop=int(log_ns) + 1):
            return reader.deserialize(raw, conn.msgtype), conn
        raise ConversionError(f"{path}: message at {log_ns} ns on {topics[conn_key]} vanished (frame {i}).")

    def read_rgb(i: int) -> np.ndarray:
        msg, conn = fetch("rgb_topic", rgb_log[i], i)
        where = f"{path} {conn.topic} frame {i} (stamp {rgb_ns[i]})"
        return image_to_rgb(*decode_any(msg, conn.msgtype, where), where)

    def read_depth(i: int) -> np.ndarray:
        msg, conn = fetch("depth_topic", depth_pick[i], i)
        where = f"{path} {conn.topic} for frame {i} (stamp {rgb_ns[i]})"
        return image_to_depth_m(*decode_any(msg, conn.msgtype, where), where)

    if info is not None:
        k = info.k if hasattr(info, "k") else info.K
        intr = Intrinsics(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(info.width), int(info.height))
    else:
        first = read_rgb(0)
        intr = Intrinsics(float("nan"), float("nan"), float("nan"), float("nan"), first.shape[1], first.shape[0])
    return RawEpisode(
        name=spec.name,
        source_path=str(path),
        stamps_ns=rgb_ns,
        read_rgb=read_rgb,
        read_depth=read_depth,
        odom_ns=odom_ns_arr[keep_o],
        odom_poses=odom_arr[keep_o],
        intrinsics=intr,
        task=options.task or f"drive ({path.stem})",
        frame_names=[f"{topics['rgb_topic']}@{t}" for t in rgb_ns],
        depth_source=f"ROS {topics['depth_topic']} (REP 118: 16UC1 mm with 0 invalid, or 32FC1 m with NaN/inf)",
        cmd_ns=np.asarray(cmd_ns, np.int64)[np.argsort(cmd_ns, kind="stable")] if cmd_ns else None,
        cmds=np.asarray(cmds, np.float32)[np.argsort(cmd_ns, kind="stable")] if cmd_ns else None,
        dropped=Counter(dropped),
        close=reader.close,
    )
