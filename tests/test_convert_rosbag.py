"""ROS 1 / ROS 2 (sqlite3, MCAP) / bare MCAP -> LeRobotDataset; decoders; sync; real Spot messages."""

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from fixtures_convert import ROS_TOPICS, V, W_Z, assert_contract, frame_images, load, write_bag

from dataset_conversion.convert import convert
from dataset_conversion.errors import ConversionError
from dataset_conversion.sources import rosbag as R
from dataset_conversion.sources.base import ReaderOptions

SIZE = 32
REPO_ROOT = Path(__file__).resolve().parents[1]
# The project's shared/ folder sits inside the checkout or next to it, depending on the machine.
_SPOT_DIRS = [root / "shared" / "data" / "ros1_spot" for root in (REPO_ROOT, REPO_ROOT.parent)]
SPOT = next((d for d in _SPOT_DIRS if d.is_dir()), _SPOT_DIRS[-1])


def run(src, out, **kw):
    opts = kw.pop("options", ReaderOptions(**ROS_TOPICS))
    return convert("rosbag", src, "local/x", out, image_size=SIZE, workers=1, progress=False, reader_options=opts, **kw)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap", "bare_mcap"])
def test_each_bag_kind_converts_with_synchronised_values(tmp_path, kind):
    path = write_bag(tmp_path / ("b.bag" if kind == "ros1" else "b"), "mcap" if kind == "bare_mcap" else kind, n=10)
    if kind == "bare_mcap":
        path = next(path.glob("*.mcap"))
    summary = run(path, tmp_path / "out", action_from="poses")
    assert summary.episodes == 1 and summary.frames == 9
    ds = assert_contract(tmp_path / "out", SIZE)
    a = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    np.testing.assert_allclose(a[:, 0], V, atol=2e-3)
    np.testing.assert_allclose(a[:, 2], W_Z, atol=2e-3)
    assert ds[0]["source_stamp_ns"].item() == 1_650_000_000_000_000_000  # header stamp, not the log time
    import json

    intr = json.loads((tmp_path / "out" / "meta" / "conversion.json").read_text())["episodes"][0]["intrinsics"]
    assert intr["fx"] == pytest.approx(16 * SIZE / 24)  # CameraInfo K (fx = 16), after the 32x24 -> 24x24 crop -> 32


def test_depth_sync_drops_frames_without_depth_and_splits_at_gaps(tmp_path):
    bag = write_bag(tmp_path / "s.bag", "ros1", n=14, skip_depth=(3,), depth_offset_ns=20_000_000, gap_after=9)
    summary = run(bag, tmp_path / "out")
    assert summary.dropped["no depth within half an RGB period"] == 1
    # frame 3 missing splits 0-2 | 4-9, then the 2 s pause splits off 10-13: three episodes, last frames dropped
    assert summary.episodes == 3 and summary.frames == 2 + 5 + 3
    with pytest.raises(ConversionError, match="higher than the source frame rate"):
        run(bag, tmp_path / "out2", fps=30)


def test_commands_are_held_from_the_cmd_topic(tmp_path):
    bag = write_bag(tmp_path / "c.bag", "ros1", n=8)
    run(bag, tmp_path / "out", action_from="commands")
    np.testing.assert_allclose(load(tmp_path / "out")[3]["action"].numpy(), [V, 0, W_Z], atol=1e-6)


def test_missing_topic_lists_the_topics_that_exist(tmp_path):
    bag = write_bag(tmp_path / "m.bag", "ros1", n=5)
    opts = ReaderOptions(**{**ROS_TOPICS, "depth_topic": "/camera/aligned_depth"})
    with pytest.raises(ConversionError, match=r"topic '/camera/aligned_depth' \(depth topic\) is not in the bag\. "
                                              r"Topics in the bag:\n  /cam/camera_info \(sensor_msgs/msg/CameraInfo\)"):
        run(bag, tmp_path / "out", options=opts)
    with pytest.raises(ConversionError, match=r"(?s)no topic given for rgb\. Pass --rgb-topic or --topics MAP\. Topics in the bag:.*/cam/color"):
        run(bag, tmp_path / "out", options=ReaderOptions(depth_topic="/cam/depth", odom_topic="/odom"))


def _image(enc, arr, big=False, pad=0):
    h, w = arr.shape[:2]
    dt = arr.dtype.newbyteorder(">" if big else "<")
    rows = np.ascontiguousarray(arr.astype(dt)).view(np.uint8).reshape(h, -1)
    data = np.concatenate([rows, np.full((h, pad), 7, np.uint8)], 1).reshape(-1)
    return SimpleNamespace(encoding=enc, height=h, width=w, is_bigendian=int(big), step=rows.shape[1] + pad, data=data)


def test_image_encodings_endianness_and_row_padding():
    rgb, depth = frame_images(2, 6, 5)
    got, enc = R.decode_image(_image("bgr8", rgb[..., ::-1], pad=3), "t")
    assert (R.image_to_rgb(got, enc, "t") == rgb).all()
    got, enc = R.decode_image(_image("mono8", rgb[..., 0], pad=1), "t")
    assert (R.image_to_rgb(got, enc, "t") == rgb[..., :1]).all()
    mm = np.rint(depth * 1000).astype(np.uint16)
    for big in (False, True):
        got, enc = R.decode_image(_image("16UC1", mm, big=big, pad=2), "t")
        assert (got == mm).all() and got.dtype == np.uint16
        f = np.where(depth > 0, depth, np.nan).astype(np.float32)
        got, enc = R.decode_image(_image("32FC1", f, big=big, pad=4), "t")
        assert np.array_equal(got, f, equal_nan=True)
        np.testing.assert_allclose(R.image_to_depth_m(got, enc, "t"), depth, atol=1e-6)
    short = _image("rgb8", rgb)
    short.data = short.data[:-10]
    with pytest.raises(ConversionError, match="truncated"):
        R.decode_image(short, "bag /cam @ 12")


def test_compressed_jpeg_and_png():
    rgb, depth = frame_images(1, 16, 16)
    ok, png = cv2.imencode(".png", rgb[..., ::-1])
    got, enc = R.decode_compressed(SimpleNamespace(format="rgb8; png compressed bgr8", data=png.reshape(-1)), "t")
    assert enc == "rgb8" and (got == rgb).all()
    mm = np.rint(depth * 1000).astype(np.uint16)
    ok, png16 = cv2.imencode(".png", mm)
    got, enc = R.decode_compressed(SimpleNamespace(format="16UC1; png compressed", data=png16.reshape(-1)), "t")
    assert enc == "16uc1" and (got == mm).all()
    with pytest.raises(ConversionError, match="QOI-compressed images"):
        R.decode_compressed(SimpleNamespace(format="qoi; rgb8", data=b"qoif"), "t")


def _spot(name):
    if not SPOT.is_dir():
        pytest.skip(f"real Spot bags not found at {SPOT} (shared/ is expected inside or next to the repository)")
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([SPOT / name]) as reader:
        for conn, t, raw in reader.messages():
            out[conn.topic] = (reader.deserialize(raw, conn.msgtype), conn.msgtype)
    return out


def test_real_spot_messages_decode_to_the_raw_values():
    raw = _spot("image_transport_codecs/raw.bag")
    comp = _spot("image_transport_codecs/compressed.bag")
    cdepth = _spot("image_transport_codecs/compressedDepth.bag")
    depth, enc = R.decode_any(*raw["/spot/depth/frontleft/image"], "raw")
    assert enc == "16uc1" and depth.shape == (240, 424) and depth.dtype == np.uint16 and depth.max() > 0
    png_depth, _ = R.decode_any(*comp["/spot/depth/frontleft/image/compressed"], "png")
    cd_depth, _ = R.decode_any(*cdepth["/spot/depth/frontleft/image/compressedDepth"], "compressedDepth")
    assert np.array_equal(png_depth, depth) and np.array_equal(cd_depth, depth)  # lossless: exactly equal
    metres = R.image_to_depth_m(depth, enc, "raw")
    assert (metres[depth == 0] == 0).all() and np.allclose(metres[depth > 0], depth[depth > 0] / 1000)
    mono, enc = R.decode_any(*raw["/spot/camera/frontleft/image"], "raw")
    msg = raw["/spot/camera/frontleft/image"][0]
    assert enc == "mono8" and mono.shape == (480, 640)
    assert np.array_equal(mono.reshape(-1), np.frombuffer(bytes(msg.data), np.uint8))
    colour, enc = R.decode_any(*raw["/spot/camera/hand_color/image"], "raw")
    first = np.frombuffer(bytes(raw["/spot/camera/hand_color/image"][0].data[:3]), np.uint8)
    assert enc == "rgb8" and (R.image_to_rgb(colour, enc, "t")[0, 0] == first).all()
    # jpeg is lossy: the decoded images must match the raw ones closely (and not with channels swapped)
    jpeg_rgb, _ = R.decode_any(*comp["/spot/camera/hand_color/image/compressed"], "jpeg")
    err = np.abs(jpeg_rgb.astype(float) - colour).mean()
    swapped = np.abs(jpeg_rgb[..., ::-1].astype(float) - colour).mean()
    assert err < 8 and err < 0.75 * swapped, (err, swapped)  # measured: 5.2 vs 8.3
    jpeg_mono, _ = R.decode_any(*comp["/spot/camera/frontleft/image/compressed"], "jpeg")
    assert np.abs(jpeg_mono.astype(float) - mono).mean() < 8
    qoi_raw = _spot("qoi_image_transport/raw.bag")["/spot/camera/hand_color/image"]
    assert np.array_equal(R.decode_any(*qoi_raw, "raw")[0], colour)
