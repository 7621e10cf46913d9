"""Depth: decoding, units, invalid pixels, resizing and the storage quantiser.

Convention inside the converter and in the dataset: float32 **metres**, **0 = invalid** (no data).
- uint16 millimetre sources (REP 118 16UC1, RealSense, OAK-D, robolog PNGs): 0 stays invalid.
- float metre sources (REP 118 32FC1, ZED, TartanGround): NaN, -inf (too close), values <= 0 -> invalid 0;
  +inf (too far) and everything beyond DEPTH_MAX_M saturate at DEPTH_MAX_M (far, still valid).
- Valid depths are floored at MIN_VALID_M so they can never collide with the invalid code.
- Resizing is nearest-neighbour: never blend across depth edges (or with invalid pixels).

Storage (LeRobot 0.6.1 native depth video, `info.is_depth_map`): 12-bit log-quantised HEVC, coded
**lossless and all-intra** (`g=1`). Inter-coded lossless HEVC was measured here to corrupt a few pixels of
noisy frames (up to hundreds of codes), all-intra round-trips bit-exactly. The quantiser is
    code = rint(4095 * log((d + shift) / (d_min + shift)) / log((d_max + shift) / (d_min + shift)))
with d_min = 0 m (code 0 decodes to exactly 0 m = invalid, so the invalid convention survives storage),
d_max = 20 m (outdoor range; beyond saturates) and shift = 1 m. The step grows with depth as (d + shift) *
(exp(step_log) - 1): quantisation error <= 0.37 mm at 0 m, <= 0.75 mm at 1 m, <= 3.9 mm at 10 m; LeRobot's
default millimetre read-back adds <= 0.5 mm of rounding. See `quantisation_error_bound_m`.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import cv2
import numpy as np

from dataset_conversion.errors import ConversionError

DEPTH_MIN_M = 0.0  # code 0: invalid (0 m) -- keeps "0 = invalid" through the quantiser
DEPTH_MAX_M = 20.0  # code 4095: far saturation
DEPTH_SHIFT_M = 1.0  # log offset: finer steps near the camera, where the model's 0-1 m band lives
DEPTH_USE_LOG = True
DEPTH_QMAX = 4095  # 12-bit codes
MIN_VALID_M = 0.001  # valid depths below 1 mm are floored here (code >= 1, never read back as invalid)
INVALID_DEPTH = 0.0


def depth_encoder_config():
    """LeRobot's DepthEncoderConfig for our storage choice (lossless all-intra 12-bit HEVC, quiet x265)."""
    from lerobot.configs.video import DepthEncoderConfig

    return DepthEncoderConfig(
        depth_min=DEPTH_MIN_M,
        depth_max=DEPTH_MAX_M,
        shift=DEPTH_SHIFT_M,
        use_log=DEPTH_USE_LOG,
        g=1,  # all-intra: lossless inter frames do not round-trip bit-exactly (see module docstring)
        preset="ultrafast",  # lossless, so the preset only trades file size for speed
        extra_options={"x265-params": "lossless=1:log-level=error"},
    )


def quantisation_error_bound_m(depth_m: np.ndarray | float) -> np.ndarray:
    """Largest |stored - true| depth (metres) of the quantiser at depth d (half a code step, float32 slack)."""
    step_log = math.log((DEPTH_MAX_M + DEPTH_SHIFT_M) / (DEPTH_MIN_M + DEPTH_SHIFT_M)) / DEPTH_QMAX
    d = np.asarray(depth_m, dtype=np.float64)
    return 0.5 * (d + DEPTH_SHIFT_M) * math.expm1(step_log) + 1e-6 * (1.0 + d)


def depth_convention() -> dict:
    """What the dataset's depth values mean (recorded in meta/conversion.json)."""
    return {
        "unit_stored": "m",
        "unit_read_back": "mm by default (LeRobotDataset depth_output_unit='mm'); pass 'm' for metres",
        "invalid": "0 (no data: 0, NaN, -inf or <= 0 in the source)",
        "far": f"saturates at {DEPTH_MAX_M} m (+inf and anything farther, e.g. sky)",
        "type": "z-depth along the optical axis",
        "resize": "nearest neighbour",
        "storage": "LeRobot native depth video: 12-bit log-quantised HEVC, lossless, all-intra",
        "quantiser": {"depth_min": DEPTH_MIN_M, "depth_max": DEPTH_MAX_M, "shift": DEPTH_SHIFT_M, "use_log": DEPTH_USE_LOG},
        "max_error_m": {"0m": float(quantisation_error_bound_m(0.0)), "1m": float(quantisation_error_bound_m(1.0)),
                        "10m": float(quantisation_error_bound_m(10.0))},
    }


# ----------------------------------------------------------------------------------------------- units
def to_metres(depth: np.ndarray, unit: str, where: str) -> np.ndarray:
    """Source depth (H, W) in `unit` ("mm" integer or "m" float) -> float32 metres with 0 = invalid."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[-1] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise ConversionError(f"{where}: depth must be one channel (H, W), got shape {depth.shape}.")
    if unit == "mm":
        if not np.issubdtype(depth.dtype, np.integer):
            raise ConversionError(
                f"{where}: millimetre depth must be an integer image (16-bit PNG), got dtype {depth.dtype}. "
                "Store float depth as .npy metres, or set depth_unit to 'm'."
            )
        metres = depth.astype(np.float32) / 1000.0  # 0 stays 0 = invalid
    elif unit == "m":
        if not np.issubdtype(depth.dtype, np.floating):
            raise ConversionError(
                f"{where}: metre depth must be float (32FC1 / .npy float32), got dtype {depth.dtype}. "
                "Integer depth images are millimetres: set depth_unit to 'mm'."
            )
        metres = depth.astype(np.float32)
        metres = np.where(np.isposinf(metres), DEPTH_MAX_M, metres)
        metres = np.where(np.isfinite(metres) & (metres > 0), metres, INVALID_DEPTH).astype(np.float32)
    else:
        raise ConversionError(f"{where}: unknown depth unit {unit!r}; use 'mm' or 'm'.")
    valid = metres > 0
    return np.where(valid, np.clip(metres, MIN_VALID_M, DEPTH_MAX_M), INVALID_DEPTH).astype(np.float32)


# ----------------------------------------------------------------------------------------------- geometry
def center_square(height: int, width: int) -> tuple[int, int, int]:
    """(top, left, side) of the centred square crop used for every image (RGB and depth alike)."""
    side = min(height, width)
    return (height - side) // 2, (width - side) // 2, side


def crop_resize_rgb(rgb: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 3) uint8 -> centred square crop -> (size, size, 3) uint8 with INTER_AREA (INTER_LINEAR to upscale)."""
    top, left, side = center_square(*rgb.shape[:2])
    crop = rgb[top : top + side, left : left + side]
    if side == size:
        return np.ascontiguousarray(crop)
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interp)


def crop_resize_depth(depth_m: np.ndarray, size: int) -> np.ndarray:
    """(H, W) float32 metres -> centred square crop -> (size, size) with nearest neighbour (no blending)."""
    top, left, side = center_square(*depth_m.shape[:2])
    crop = depth_m[top : top + side, left : left + side]
    if side == size:
        return np.ascontiguousarray(crop)
    # Sample the pixel whose centre is nearest to each output pixel centre (cv2's INTER_NEAREST is off by half).
    idx = np.minimum(((np.arange(size) + 0.5) * side / size).astype(np.int64), side - 1)
    return np.ascontiguousarray(crop[idx[:, None], idx[None, :]])


def resized_intrinsics(fx: float, fy: float, cx: float, cy: float, width: int, height: int, size: int) -> dict:
    """Pinhole intrinsics after the centred square crop and the resize to (size, size)."""
    top, left, side = center_square(height, width)
    s = size / side
    return {"fx": fx * s, "fy": fy * s, "cx": (cx - left) * s, "cy": (cy - top) * s, "width": size, "height": size}


# ----------------------------------------------------------------------------------------------- files
def read_depth_png16(path: Path) -> np.ndarray:
    """16-bit single-channel PNG (millimetres) -> (H, W) uint16."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConversionError(f"{path}: cannot read the depth PNG (missing, truncated or not an image).")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise ConversionError(
            f"{path}: depth PNG must be 16-bit single channel (millimetres), got dtype {img.dtype} shape "
            f"{img.shape}. Save it as uint16, e.g. cv2.imwrite(path, depth_mm.astype(np.uint16))."
        )
    return img


def read_depth_npy(path: Path) -> np.ndarray:
    """.npy float depth (metres) -> (H, W) float32."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise ConversionError(f"{path}: cannot read the depth .npy ({err}).") from err
    if not np.issubdtype(arr.dtype, np.floating):
        raise ConversionError(f"{path}: .npy depth must be float metres, got dtype {arr.dtype}.")
    return arr.astype(np.float32)


def read_tartan_depth_png(path: Path) -> np.ndarray:
    """TartanGround depth: float32 metres packed losslessly into a 4-channel uint8 PNG -> (H, W) float32."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConversionError(f"{path}: cannot read the depth PNG (missing, truncated or not an image).")
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 4:
        raise ConversionError(
            f"{path}: TartanGround depth must be a 4-channel uint8 PNG holding float32, got dtype {img.dtype} "
            f"shape {img.shape}."
        )
    return np.ascontiguousarray(img).view("<f4")[..., 0]


def write_tartan_depth_png(path: Path, depth_m: np.ndarray) -> None:
    """Inverse of read_tartan_depth_png (used by the synthetic renderer and tests)."""
    packed = np.ascontiguousarray(depth_m.astype("<f4"))[..., None].view(np.uint8)  # (H, W, 4)
    cv2.imwrite(str(path), packed)


def read_rgb(path: Path) -> np.ndarray:
    """8-bit colour (or grey) PNG/JPEG -> (H, W, 3) uint8 RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConversionError(f"{path}: cannot read the RGB image (missing, truncated or not a PNG/JPEG).")
    if img.dtype != np.uint8:
        raise ConversionError(f"{path}: RGB images must be 8-bit, got dtype {img.dtype}.")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


# ----------------------------------------------------------------------------------------------- ROS
COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")  # format, depthQuantA, depthQuantB (12 bytes)


def decode_compressed_depth(data: bytes, fmt: str, where: str) -> tuple[np.ndarray, str]:
    """compressed_depth_image_transport payload -> ((H, W) array, unit).

    16UC1: the PNG holds millimetres (unit "mm"). 32FC1: the PNG holds quantised inverse depth v (uint16),
    depth = quantA / (v - quantB) metres, v = 0 invalid (returned as NaN, unit "m").
    """
    if len(data) <= COMPRESSED_DEPTH_HEADER.size:
        raise ConversionError(f"{where}: compressedDepth payload of {len(data)} bytes has no image after the header.")
    _, quant_a, quant_b = COMPRESSED_DEPTH_HEADER.unpack_from(data)
    img = cv2.imdecode(np.frombuffer(data, np.uint8, offset=COMPRESSED_DEPTH_HEADER.size), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConversionError(f"{where}: compressedDepth image could not be decoded (expected a PNG after 12 bytes).")
    encoding = fmt.split(";")[0].strip().lower()
    if encoding == "16uc1" or (encoding == "" and img.dtype == np.uint16 and quant_a == 0):
        return img, "mm"
    if encoding == "32fc1":
        v = img.astype(np.float32)
        with np.errstate(divide="ignore"):
            depth = np.where(img > 0, quant_a / (v - quant_b), np.nan).astype(np.float32)
        return depth, "m"
    raise ConversionError(f"{where}: unsupported compressedDepth encoding {fmt!r}; expected 16UC1 or 32FC1.")
