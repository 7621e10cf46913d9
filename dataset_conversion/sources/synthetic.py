"""`synthetic`: built-in procedural scenes with true metric depth, written in the real on-disk layouts.

A float32 numpy ray caster against analytic primitives (a ground plane, row cylinders, spheres, vertical
cylinders), deterministic by seed. Three domains make two controlled shifts away from `field`:

| | `field` (in-domain) | `field_dusk` (appearance shift) | `offroad` (geometry shift) |
|---|---|---|---|
| layout written | robolog | robolog | TartanGround |
| geometry | crop rows (horizontal cylinders along x, 0.76 m apart, hashed plant gaps) on flat soil; a distant tree line (1-9 deg high, beyond the stereo range) | identical to `field` (same generator, same seed -> same rows and the same trajectories) | flat ground with mounds (buried spheres), rocks (spheres), trees (trunk cylinders + canopy spheres); no rows |
| camera | 0.78 m high, 0.35 m ahead of the base, pitched 35 deg down | as `field` | 0.45 m high, 0.2 m ahead, pitched 10 deg down |
| motion | wheeled: 0.3-1.2 m/s segments, stops, turns up to 0.48 rad/s, terrain heave/roll/pitch along the path | as `field` | legged: 0.5-1.8 m/s, sideways steps up to 0.5 m/s, turns up to 0.5 rad/s, stronger and shorter-wavelength gait bob, no heading limit |
| soil / ground | brown, value noise at 6 and 40 /m, furrows along the rows | grey-violet clay, noise at 3 and 25 /m | `field`'s soil (no furrows, there are no rows); mounds in soil colour, rocks grey-brown, bark brown |
| plants | green, leafy stripes | olive-yellow, finer stripes | canopies in `field`'s plant green |
| light and sky | sun 29-63 deg high, ambient 0.35, white light; blue sky, dark green tree line | sun 6-14 deg high (long shadows), ambient 0.35, orange light; orange-to-violet sky, tree line as a dark silhouette | as `field` |
| depth | metric z-depth; 0 (invalid) beyond 10 m and for ~1 % dropout pixels, 16-bit mm PNG | as `field` | float32 PNG, sky at 1e4 m, no dropout |

Motion: each episode is a chain of segments (0.6-2 s) with a commanded forward speed (or a stop), a yaw rate
(or straight) and, legged only, a sideways speed; the base follows each command with a first-order lag. Heave,
roll and pitch follow the distance travelled (terrain under the wheels, or the gait), so they stop with the base
and make dz, droll and dpitch independent of dx and dyaw. So most of the variance of every `delta_pose`
dimension lies within episodes (see `dataset_conversion/scene_stats.py` and its test).

The camera is a 90 degree pinhole (fx = fy = cx = cy = size / 2); the ground at the bottom edge of the field
image is 0.53-0.6 m away, so the 0-1 m depth band the model uses is populated. Per-frame work is bounded by
culling: an object is ray-tested only on the pixels of its projected bounding box.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import compose, ned_to_flu, quat_from_euler, quat_to_matrix
from dataset_conversion.sources import robolog, tartanground
from dataset_conversion.sources.base import Intrinsics

DOMAINS = ("field", "field_dusk", "offroad")
READER_OF_DOMAIN = {"field": "robolog", "field_dusk": "robolog", "offroad": "tartanground"}
FPS = 10
MARKER = "render.json"
SKY_DEPTH_M = 1.0e4  # TartanGround's sky value
FIELD_STEREO_RANGE_M = 10.0  # field depth beyond this is invalid (0), like a stereo camera's range
FIELD_DROPOUT = 0.01  # share of field depth pixels dropped (0) at random
PIXEL_NOISE = 0.01  # sigma of the per-pixel RGB noise (colours in [0, 1])
F32 = np.float32


@dataclass(frozen=True)
class RenderSettings:
    domain: str
    n_episodes: int
    n_frames: int
    image_size: int
    seed: int


@dataclass(frozen=True)
class Look:
    """Appearance of a domain: colours (linear RGB in [0, 1]), texture frequencies (1/m) and light."""

    soil: tuple[float, float, float]
    soil_freq: tuple[float, float]  # coarse and fine value-noise octaves of the soil
    plant: tuple[float, float, float]
    plant_tone: tuple[float, float, float]  # per-plant colour variation added to `plant`
    leaf_freq: float  # leafy stripes on the plants (rad/m along x)
    sky_horizon: tuple[float, float, float]
    sky_zenith: tuple[float, float, float]
    treeline: tuple[float, float, float]  # the field's distant edge (a hedge / tree line on the horizon)
    sun_elevation: tuple[float, float]  # rad, drawn per episode (azimuth uniform)
    ambient: float
    direct: float
    light: tuple[float, float, float]  # colour of the sunlight


@dataclass(frozen=True)
class Motion:
    """Segment-wise speed / yaw-rate profile of a base, and the heave / roll / pitch of its terrain or gait."""

    speed: tuple[float, float]  # m/s forward speed of a driving segment
    lateral: float  # max |sideways speed| m/s of a segment (0: a wheeled base)
    yaw_rate: float  # max |yaw rate| rad/s of a turning segment
    p_stop: float  # chance that a segment is a stop
    p_straight: float  # chance that a driving segment does not turn
    segment_s: tuple[float, float]  # segment duration range
    tau_s: float  # first-order response time of the base to a new command
    heading_limit: float  # rad: beyond this from the start heading a turn heads back (rows stay in view)
    heave: float  # m amplitude of vertical motion along the path
    roll: float  # rad amplitude
    pitch: float  # rad amplitude
    wavelength: tuple[float, float]  # m, of the heave / roll / pitch undulations along the path


FIELD_LOOK = Look(
    soil=(0.45, 0.33, 0.22), soil_freq=(6.0, 40.0), plant=(0.18, 0.45, 0.12), plant_tone=(0.10, 0.12, 0.02),
    leaf_freq=90.0, sky_horizon=(0.44, 0.56, 0.74), sky_zenith=(0.55, 0.70, 0.92), treeline=(0.16, 0.26, 0.14),
    sun_elevation=(0.5, 1.1),
    ambient=0.35, direct=0.75, light=(1.0, 1.0, 1.0),
)
DUSK_LOOK = Look(
    soil=(0.42, 0.34, 0.38), soil_freq=(3.0, 25.0), plant=(0.34, 0.36, 0.10), plant_tone=(0.12, 0.06, 0.02),
    leaf_freq=150.0, sky_horizon=(0.95, 0.55, 0.30), sky_zenith=(0.30, 0.28, 0.50), treeline=(0.12, 0.08, 0.12),
    sun_elevation=(0.10, 0.25),
    ambient=0.35, direct=1.0, light=(1.0, 0.72, 0.45),
)
LOOKS = {"field": FIELD_LOOK, "field_dusk": DUSK_LOOK, "offroad": FIELD_LOOK}
FIELD_MOTION = Motion(
    speed=(0.3, 1.2), lateral=0.0, yaw_rate=0.48, p_stop=0.15, p_straight=0.25, segment_s=(0.8, 2.0), tau_s=0.25,
    heading_limit=0.6, heave=0.01, roll=0.04, pitch=0.02, wavelength=(0.6, 1.4),
)
OFFROAD_MOTION = Motion(
    speed=(0.5, 1.8), lateral=0.5, yaw_rate=0.5, p_stop=0.1, p_straight=0.2, segment_s=(0.6, 1.6), tau_s=0.2,
    heading_limit=math.inf, heave=0.03, roll=0.05, pitch=0.04, wavelength=(0.8, 1.6),
)


# ----------------------------------------------------------------------------------------------- helpers
def _hash01(*ints: np.ndarray) -> np.ndarray:
    """Deterministic per-integer-tuple uniform numbers in [0, 1) (vectorised 32-bit integer hash), float32."""
    h = np.uint32(0x9E3779B9)
    for k, v in enumerate(ints):
        v = np.asarray(v).astype(np.int64).astype(np.uint32)
        h = (h ^ v) * np.uint32(0x85EBCA6B + 2 * k)
        h = h ^ (h >> np.uint32(13))
    h = h * np.uint32(0xC2B2AE35)
    h = h ^ (h >> np.uint32(16))
    return (h >> np.uint32(8)).astype(F32) * F32(1.0 / 16777216.0)


NOISE_LATTICE = 256  # value noise repeats every 256 lattice cells (42 m at 6 /m, 6.4 m at 40 /m)


@lru_cache(maxsize=32)
def _noise_lattice(seed: int) -> np.ndarray:
    """(L + 1, L + 1) hashed lattice values of one seed, periodic (the last row / column repeat the first)."""
    i = np.arange(NOISE_LATTICE + 1) % NOISE_LATTICE
    return _hash01(i[None, :], i[:, None], seed)


def _value_noise(x: np.ndarray, y: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) at world coordinates (bilinear between lattice values, smoothstep)."""
    gx, gy = x * F32(scale), y * F32(scale)
    fx0, fy0 = np.floor(gx), np.floor(gy)
    fx, fy = gx - fx0, gy - fy0
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = fx0.astype(np.int64) % NOISE_LATTICE, fy0.astype(np.int64) % NOISE_LATTICE
    lat = _noise_lattice(seed)
    v00, v10, v01, v11 = lat[iy, ix], lat[iy, ix + 1], lat[iy + 1, ix], lat[iy + 1, ix + 1]
    return (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy


def _camera_rays(size: int) -> np.ndarray:
    """(P, 3) float32 ray directions in the camera body (FLU, x = optical axis), x = 1 (t is the z-depth)."""
    f = c = size / 2
    v, u = np.mgrid[0:size, 0:size] + 0.5
    return np.stack([np.ones(size * size), -(u.ravel() - c) / f, -(v.ravel() - c) / f], axis=1).astype(F32)


def _sun(rng: np.random.Generator, look: Look) -> np.ndarray:
    el, az = rng.uniform(*look.sun_elevation), rng.uniform(0, 2 * np.pi)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)], dtype=F32)


def _sky(d: np.ndarray, look: Look) -> np.ndarray:
    """(P, 3) sky colour along world directions d: horizon colour blending into the zenith colour."""
    up = np.clip(d[:, 2:3] / np.linalg.norm(d, axis=1, keepdims=True), 0, 1)
    return np.array(look.sky_horizon, F32) * (1 - up) + np.array(look.sky_zenith, F32) * up


def _light(look: Look, lambert: np.ndarray, shadow: np.ndarray) -> np.ndarray:
    """(P, 3) light reaching each surface point: ambient plus the coloured sun where not in shadow."""
    direct = (F32(look.direct) * lambert * ~shadow)[:, None]
    return F32(look.ambient) + direct * np.array(look.light, F32)


def _frame_noise(rng: np.random.Generator, colour: np.ndarray) -> np.ndarray:
    noise = rng.standard_normal(colour.shape, dtype=F32) * F32(PIXEL_NOISE)
    return (np.clip(colour + noise, 0, 1) * 255).astype(np.uint8)


# ----------------------------------------------------------------------------------------------- motion
def _base_trajectory(rng: np.random.Generator, duration: float, dt: float, motion: Motion):
    """Base poses on a fine clock: (t (M,) s, poses (M, 7) FLU, velocities (M, 3) `v_x v_y w_z` in the base)."""
    heading0 = rng.uniform(-0.05, 0.05)
    heave_l, roll_l, pitch_l = rng.uniform(*motion.wavelength, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    v, vl, w, yaw = [0.0], [0.0], [0.0], [heading0]
    state = np.array([rng.uniform(*motion.speed) * 0.5, 0.0, 0.0])  # already rolling at the start
    n_total = int(math.ceil(duration / dt))
    n = 0
    while n < n_total:
        seg = max(1, int(rng.uniform(*motion.segment_s) / dt))
        stop = rng.random() < motion.p_stop
        target_v = 0.0 if stop else rng.uniform(*motion.speed)
        target_vl = 0.0 if stop or motion.lateral == 0 else rng.uniform(-motion.lateral, motion.lateral)
        turn = 0.0 if stop or rng.random() < motion.p_straight else rng.uniform(-motion.yaw_rate, motion.yaw_rate)
        off = yaw[-1] - heading0
        if abs(off) > motion.heading_limit:  # head back towards the rows
            turn = -math.copysign(rng.uniform(0.5, 1.0) * motion.yaw_rate, off)
        target = np.array([target_v, target_vl, turn])
        decay = np.exp(-np.arange(1, seg + 1) * dt / motion.tau_s)[:, None]  # (seg, 1)
        vel = target + (state - target) * decay  # (seg, 3) first-order response
        state = vel[-1]
        v.extend(vel[:, 0])
        vl.extend(vel[:, 1])
        w.extend(vel[:, 2])
        yaw.extend(yaw[-1] + np.cumsum(vel[:, 2]) * dt)
        n += seg
    v, vl, w, yaw = (np.asarray(a[: n_total + 1]) for a in (v, vl, w, yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    x = np.concatenate([[0.0], np.cumsum((v * c - vl * s)[:-1]) * dt])
    y = np.concatenate([[0.0], np.cumsum((v * s + vl * c)[:-1]) * dt])
    path = np.concatenate([[0.0], np.cumsum(np.hypot(v, vl)[:-1]) * dt])  # distance travelled
    z = motion.heave * np.sin(2 * np.pi * path / heave_l + phases[0])
    roll = motion.roll * np.sin(2 * np.pi * path / roll_l + phases[1])
    pitch = motion.pitch * np.sin(2 * np.pi * path / pitch_l + phases[2])
    poses = np.concatenate([np.stack([x, y, z], 1), quat_from_euler(roll, pitch, yaw)], 1)
    return np.arange(n_total + 1) * dt, poses, np.stack([v, vl, w], 1)


def _mount(x: float, z: float, pitch_deg: float) -> np.ndarray:
    """(7,) camera pose in the base: `x` ahead, `z` up, pitched down by `pitch_deg`."""
    return np.concatenate([[x, 0.0, z], quat_from_euler(0.0, math.radians(pitch_deg), 0.0)])


# ----------------------------------------------------------------------------------------------- field
ROW_SPACING = 0.76
PLANT_PITCH = 0.30
PLANT_RADIUS = 0.12
PLANT_Z = 0.06  # axis height: plants are 0.18 m tall, half-buried cylinders
FIELD_CAMERA = _mount(0.35, 0.78, 35.0)
ROW_CANDIDATES = 6  # rows tested per ray, in the order the ray crosses them (far grazing rows beyond: ground)


def _plant_at(row_ids: np.ndarray, x: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Is there a plant at (row, x)? -> (mask, plant id). Plants every PLANT_PITCH with hashed jitter/length."""
    k = np.round(x / F32(PLANT_PITCH)).astype(np.int64)
    centre = k * F32(PLANT_PITCH) + (_hash01(row_ids, k, seed) - F32(0.5)) * F32(0.08)
    half = F32(0.07) + F32(0.05) * _hash01(row_ids, k, seed + 1)
    return np.abs(x - centre) < half, k


def _row_hits(o: np.ndarray, d: np.ndarray, t_ground: np.ndarray, seed: int):
    """Nearest plant hit of downward rays: (t (P,), row id (P,), plant id (P,)), t = inf where none.

    Rows are cylinders along world x (axis y = row * ROW_SPACING, z = PLANT_Z). A ray can only meet them
    between entering the layer z <= PLANT_Z + PLANT_RADIUS and reaching the ground, so only the rows within
    PLANT_RADIUS of the y span of that stretch are tested (at most ROW_CANDIDATES, nearest first): one
    (ray, row) pair per candidate, solved together and reduced per ray.
    """
    P = len(d)
    t_in = np.maximum((F32(PLANT_Z + PLANT_RADIUS) - o[2]) / d[:, 2], 0)  # o is above the layer
    y_in, y_out = o[1] + t_in * d[:, 1], o[1] + t_ground * d[:, 1]
    fwd = d[:, 1] >= 0
    lo = np.ceil((np.minimum(y_in, y_out) - PLANT_RADIUS) / ROW_SPACING).astype(np.int64)
    hi = np.floor((np.maximum(y_in, y_out) + PLANT_RADIUS) / ROW_SPACING).astype(np.int64)
    count = np.clip(hi - lo + 1, 0, ROW_CANDIDATES)
    first = np.where(fwd, lo, hi)
    step = np.where(fwd, 1, -1)
    ray = np.repeat(np.arange(P), count)  # (Q,) one entry per (ray, row) pair
    start = np.cumsum(count) - count
    k = first[ray] + step[ray] * (np.arange(len(ray)) - start[ray])  # (Q,) row ids
    dr = d[ray]
    oy = o[1] - k * F32(ROW_SPACING)
    oz = F32(o[2] - PLANT_Z)
    a = dr[:, 1] ** 2 + dr[:, 2] ** 2
    b = dr[:, 1] * oy + dr[:, 2] * oz
    disc = b * b - a * (oy**2 + oz**2 - F32(PLANT_RADIUS**2))
    sq = np.sqrt(np.maximum(disc, 0))
    tg = t_ground[ray]
    t_pair = np.full(len(ray), np.inf, dtype=F32)
    plant = np.zeros(len(ray), dtype=np.int64)
    for root in (1.0, -1.0):  # far wall (seen through a gap between plants), then the near wall wins
        t = (-b + F32(root) * sq) / a
        ok = (disc >= 0) & (t > 1e-6) & (t < tg)
        present, pid = _plant_at(k, o[0] + t * dr[:, 0], seed)
        ok &= present
        t_pair = np.where(ok, t, t_pair)
        plant = np.where(ok, pid, plant)
    t_best = np.full(P, np.inf, dtype=F32)
    row_best, plant_best = np.zeros(P, np.int64), np.zeros(P, np.int64)
    if len(ray):
        some = count > 0  # the pairs of a ray are contiguous: reduce each run
        t_best[some] = np.minimum.reduceat(t_pair, start[some])
        win = np.isfinite(t_pair) & (t_pair == t_best[ray])
        row_best[ray[win]], plant_best[ray[win]] = k[win], plant[win]
    return t_best, row_best, plant_best


def _row_shadow(points: np.ndarray, sun: np.ndarray, seed: int) -> np.ndarray:
    """Ground points (G, 3) shadowed by a plant: follow the sun ray to the row-axis height, test the nearest row."""
    t = (F32(PLANT_Z) - points[:, 2]) / sun[2]  # where the sun ray is at the axis height
    y = points[:, 1] + t * sun[1]
    x = points[:, 0] + t * sun[0]
    k = np.round(y / F32(ROW_SPACING))
    # Perpendicular distance (in the y-z plane) from the row axis to the sun ray.
    dist = np.abs(y - k * F32(ROW_SPACING)) * F32(abs(sun[2]) / math.hypot(sun[1], sun[2]))
    present, _ = _plant_at(k.astype(np.int64), x, seed)
    return (dist < PLANT_RADIUS) & present


TREELINE_DEG = (1.0, 9.0)  # elevation range of the field's distant edge above the horizon
TREELINE_BUMPS = 5  # broad hills / tree groups around the horizon


def _treeline(azimuth: np.ndarray, seed: int) -> np.ndarray:
    """Elevation (rad) of the field's distant tree line at world azimuths: a few broad bumps, fixed per seed.

    It lies far beyond the stereo range (depth invalid, like the sky) and, being at infinity, moves in the
    image with the camera's rotation only: a steady cue for yaw (and pitch) that no texture phase hides.
    """
    x = (azimuth / (2 * np.pi) % 1.0) * TREELINE_BUMPS
    k = np.floor(x).astype(np.int64)
    f = x - k
    f = f * f * (3 - 2 * f)
    a, b = _hash01(k % TREELINE_BUMPS, seed + 11), _hash01((k + 1) % TREELINE_BUMPS, seed + 11)
    h = a * (1 - f) + b * f
    lo, hi = TREELINE_DEG
    return np.radians(lo + (hi - lo) * h).astype(F32)


def _render_field(cam_pose: np.ndarray, rays: np.ndarray, sun: np.ndarray, look: Look, seed: int, size: int):
    R = quat_to_matrix(cam_pose[3:]).astype(F32)
    o = cam_pose[:3].astype(F32)
    d = rays @ R.T  # (P, 3) world directions; t along them is the z-depth
    P = len(d)
    t = np.full(P, np.inf, dtype=F32)
    down = np.flatnonzero(d[:, 2] < -1e-6)  # the rest is sky
    dd = d[down]
    t_ground = -o[2] / dd[:, 2]
    t_plant, row, plant = _row_hits(o, dd, t_ground, seed)
    is_plant = t_plant < t_ground
    t[down] = np.where(is_plant, t_plant, t_ground)
    hit = o + t[down][:, None] * dd  # (G, 3)

    pl, gr = np.flatnonzero(is_plant), np.flatnonzero(~is_plant)
    hp, hg = hit[pl], hit[gr]
    # Soil: two octaves of value noise + furrows along the rows; lit by the sun unless a plant shadows it.
    soil_n = F32(0.6) * _value_noise(hg[:, 0], hg[:, 1], look.soil_freq[0], seed) + F32(0.4) * _value_noise(
        hg[:, 0], hg[:, 1], look.soil_freq[1], seed + 7)
    furrow = F32(0.5) + F32(0.5) * np.cos(hg[:, 1] * F32(2 * np.pi / ROW_SPACING) + F32(np.pi))
    soil = np.array(look.soil, F32) * ((F32(0.7) + F32(0.5) * soil_n) * (F32(0.85) + F32(0.15) * furrow))[:, None]
    soil_light = _light(look, np.full(len(gr), max(float(sun[2]), 0.0), F32), _row_shadow(hg, sun, seed))
    # Plants: per-plant colour, leafy stripes, cylinder normals.
    tone = _hash01(row[pl], plant[pl], seed + 3)[:, None]
    leaf = F32(0.8) + F32(0.2) * np.sin(hp[:, 0] * F32(look.leaf_freq) + hp[:, 2] * F32(60.0))[:, None]
    plant_col = (np.array(look.plant, F32) + tone * np.array(look.plant_tone, F32)) * leaf
    ny = (hp[:, 1] - row[pl] * F32(ROW_SPACING)) / F32(PLANT_RADIUS)
    nz = (hp[:, 2] - F32(PLANT_Z)) / F32(PLANT_RADIUS)
    plant_light = _light(look, np.clip(ny * sun[1] + nz * sun[2], 0, 1), np.zeros(len(pl), bool))
    colour = np.empty((P, 3), dtype=F32)
    sky = np.ones(P, dtype=bool)
    sky[down] = False
    ds = d[sky]
    colour[sky] = _sky(ds, look)
    edge = np.arctan2(ds[:, 2], np.hypot(ds[:, 0], ds[:, 1])) < _treeline(np.arctan2(ds[:, 1], ds[:, 0]), seed)
    colour[np.flatnonzero(sky)[edge]] = np.array(look.treeline, F32)
    colour[down[gr]] = soil * soil_light
    colour[down[pl]] = plant_col * plant_light
    return colour.reshape(size, size, 3), t.reshape(size, size)


def _render_field_episode(out: Path, ep: int, settings: RenderSettings) -> None:
    """One robolog episode. The motion and the rows depend on (seed, ep) only, so field_dusk shares them."""
    rng = np.random.default_rng([settings.seed, ep, 1])
    look = LOOKS[settings.domain]
    look_rng = np.random.default_rng([settings.seed, ep, 1, DOMAINS.index(settings.domain)])
    fine_s, fine_poses, fine_vel = _base_trajectory(rng, (settings.n_frames + 3) / FPS, 0.001, FIELD_MOTION)
    fine_poses[:, 0] += rng.uniform(0, 3)
    fine_poses[:, 1] += np.round(rng.uniform(-3, 3) / ROW_SPACING) * ROW_SPACING + rng.normal(0, 0.03)
    fine_ns = (fine_s * 1e9).astype(np.int64)
    t0 = 1_700_000_000_000_000_000 + ep * 10**12  # a realistic epoch clock
    frame_ns = ((np.arange(settings.n_frames) + 0.5) * 1e8 + rng.uniform(-2e6, 2e6, settings.n_frames)).astype(np.int64)
    odom_ns = np.arange(0, int(fine_ns[-1] - 1e8), int(5e7), dtype=np.int64)  # 20 Hz
    cmd_ns = np.arange(0, int(fine_ns[-1] - 1e8), int(1e8), dtype=np.int64) + int(3e6)  # 10 Hz
    sun = _sun(look_rng, look)
    size = settings.image_size
    rays = _camera_rays(size)
    noise_rng = np.random.default_rng([settings.seed, ep, 3])
    cams = compose(_sample(fine_ns, fine_poses, frame_ns), FIELD_CAMERA)
    rgbs, depths = [], []
    for cam in cams:
        colour, depth = _render_field(cam, rays, sun, look, settings.seed, size)
        rgbs.append(_frame_noise(noise_rng, colour))
        mm = np.where(depth < FIELD_STEREO_RANGE_M, np.rint(depth * 1000), 0)
        dropout = noise_rng.random(depth.shape, dtype=F32) < FIELD_DROPOUT
        depths.append(np.where(dropout, 0, mm).astype(np.uint16))
    robolog.write_episode(
        out / f"episode_{ep:03d}",
        stamps_ns=frame_ns + t0,
        rgb=rgbs,
        depth_mm=depths,
        odom_ns=odom_ns + t0,
        odom_poses=_sample(fine_ns, fine_poses, odom_ns),
        intrinsics=Intrinsics(size / 2, size / 2, size / 2, size / 2, size, size),
        task="weed the crop rows",
        commands=(cmd_ns + t0, _sample(fine_ns, fine_vel, cmd_ns)),
        T_base_camera=FIELD_CAMERA.tolist(),
    )


def _sample(fine_ns, fine, query_ns):
    idx = np.clip(np.searchsorted(fine_ns, query_ns), 0, len(fine_ns) - 1)
    return fine[idx]


# ----------------------------------------------------------------------------------------------- offroad
OFFROAD_CAMERA = _mount(0.2, 0.45, 10.0)
OFFROAD_VIEW_M = 18.0  # objects farther than this are not drawn (rendering cost); sky/ground behind them
MAX_SHADOW_CASTERS = 8  # nearest visible spheres tested for cast shadows
ROCK, BARK = (0.50, 0.47, 0.43), (0.30, 0.22, 0.15)


@dataclass(frozen=True)
class OffroadScene:
    spheres: np.ndarray  # (S, 3) centres: rocks, mounds (big buried spheres), tree canopies
    radii: np.ndarray  # (S,)
    kinds: np.ndarray  # (S,) 0 rock, 1 mound, 2 canopy
    trunks: np.ndarray  # (T, 2) trunk axes (vertical cylinders from z = 0)
    trunk_r: np.ndarray  # (T,)
    trunk_h: np.ndarray  # (T,)


def _offroad_scene(rng: np.random.Generator, path_xy: np.ndarray) -> OffroadScene:
    """Rocks, mounds and trees scattered around the path, each kept clear of it by its own margin."""
    lo, hi = path_xy.min(0) - 15, path_xy.max(0) + 15

    def away(points, clearance):
        dist = np.min(np.linalg.norm(points[:, None] - path_xy[None, ::5], axis=2), axis=1)
        return points[dist > clearance]

    n_area = (hi - lo).prod()
    rocks = away(rng.uniform(lo, hi, (int(n_area / 6), 2)), 1.2)
    rock_r = rng.uniform(0.15, 0.6, len(rocks))
    mounds = away(rng.uniform(lo, hi, (int(n_area / 60), 2)), 8.0)
    mound_R = rng.uniform(3.0, 6.0, len(mounds))
    mound_h = rng.uniform(0.4, 1.5, len(mounds))
    trees = away(rng.uniform(lo, hi, (int(n_area / 25), 2)), 2.5)
    spheres = np.concatenate([
        np.c_[rocks, rock_r * 0.5], np.c_[mounds, mound_h - mound_R], np.c_[trees, np.full(len(trees), 3.4)]])
    radii = np.concatenate([rock_r, mound_R, rng.uniform(1.0, 1.6, len(trees))])
    kinds = np.concatenate([np.zeros(len(rocks)), np.ones(len(mounds)), np.full(len(trees), 2)]).astype(int)
    # Placeholders last: a point sphere and a zero-height trunk far below / away, which no ray can hit.
    return OffroadScene(
        np.r_[spheres, [[0.0, 0.0, -1e6]]].astype(F32), np.r_[radii, [0.0]].astype(F32), np.r_[kinds, [0]],
        np.r_[trees.reshape(-1, 2), [[1e6, 1e6]]].astype(F32), np.r_[np.full(len(trees), 0.18), [0.0]].astype(F32),
        np.r_[np.full(len(trees), 3.0), [0.0]].astype(F32))


def _rect_pixels(u0, u1, v0, v1, size: int):
    """Pixels of the rectangles [u0, u1) x [v0, v1) (B,) -> (object index (Q,), flat pixel index (Q,))."""
    u0, v0 = np.clip(np.floor(u0), 0, size).astype(np.int64), np.clip(np.floor(v0), 0, size).astype(np.int64)
    u1, v1 = np.clip(np.ceil(u1), 0, size).astype(np.int64), np.clip(np.ceil(v1), 0, size).astype(np.int64)
    w, h = np.maximum(u1 - u0, 0), np.maximum(v1 - v0, 0)
    n = w * h
    obj = np.repeat(np.arange(len(n)), n)
    local = np.arange(len(obj)) - np.repeat(np.cumsum(n) - n, n)
    wo = w[obj]
    return obj, (v0[obj] + local // wo) * size + u0[obj] + local % wo


FOV_CLAMP = math.pi / 4 + 0.05  # angles beyond the 90 degree field of view, clamped just outside it


def _sphere_rects(cam: np.ndarray, r: np.ndarray, size: int):
    """Image rectangles (u0, u1, v0, v1) that contain the projections of spheres (B, 3) (camera body), r (B,).

    The u (v) extent is bounded by the two planes through the camera's vertical (horizontal) image axis that
    touch the sphere; they are the tangents from the origin to the sphere's circle in the x-y (x-z) plane.
    A sphere around the camera, or one subtending nearly a half-space, gets the whole image.
    """
    f = c = size / 2
    out = []
    for j in (1, 2):
        dist = np.hypot(cam[:, 0], cam[:, j])
        theta = np.arctan2(cam[:, j], cam[:, 0])
        delta = np.arcsin(np.clip(r / np.maximum(dist, 1e-9), 0, 1))
        whole = (dist <= r) | (delta > 1.2)
        lo = np.clip(theta - delta, -FOV_CLAMP, FOV_CLAMP)
        hi = np.clip(theta + delta, -FOV_CLAMP, FOV_CLAMP)
        out += [np.where(whole, 0, c - f * np.tan(hi)), np.where(whole, size, c - f * np.tan(lo))]
    return out


def _box_rects(lo: np.ndarray, hi: np.ndarray, o: np.ndarray, R: np.ndarray, size: int):
    """Image rectangles containing world boxes [lo, hi] (B, 3): their 8 projected corners' bounding rectangle
    when the box is in front of the camera, else the rectangle of the box's circumscribed sphere."""
    corners = np.stack([np.where(np.array(m, bool), hi, lo) for m in np.ndindex(2, 2, 2)], 1)  # (B, 8, 3)
    cam = (corners - o) @ R  # (B, 8, 3) in the camera body (x = optical axis)
    f = c = size / 2
    X = np.maximum(cam[..., 0], 1e-3)
    u, v = c - f * cam[..., 1] / X, c - f * cam[..., 2] / X
    su0, su1, sv0, sv1 = _sphere_rects(((lo + hi) / 2 - o) @ R, np.linalg.norm(hi - lo, axis=1) / 2, size)
    front = cam[..., 0].min(1) > 1e-3
    return (np.where(front, u.min(1), su0), np.where(front, u.max(1), su1),
            np.where(front, v.min(1), sv0), np.where(front, v.max(1), sv1))


def _nearest_hits(P: int, obj: np.ndarray, pix: np.ndarray, t: np.ndarray):
    """Per pixel the smallest t over its (object, pixel) pairs -> (t (P,), object index (P,))."""
    t_best = np.full(P, np.inf, dtype=F32)
    which = np.zeros(P, dtype=np.int64)
    np.minimum.at(t_best, pix, t)
    win = np.isfinite(t) & (t == t_best[pix])
    which[pix[win]] = obj[win]
    return t_best, which


def _sphere_hits(o, d, pix, centres, radii):
    """Nearest positive t (Q,) of rays d[pix] from o against spheres (Q, 3), radii (Q,); inf where none."""
    dr = d[pix]
    oc = o - centres
    a = np.einsum("qi,qi->q", dr, dr)
    b = np.einsum("qi,qi->q", dr, oc)  # half of the linear term
    disc = b * b - a * (np.einsum("qi,qi->q", oc, oc) - radii * radii)
    sq = np.sqrt(np.maximum(disc, 0))
    t = (-b - sq) / a
    t = np.where(t > 1e-6, t, (-b + sq) / a)  # inside a sphere: far root
    return np.where((disc >= 0) & (t > 1e-6), t, np.inf).astype(F32)


def _trunk_hits(o, d, pix, axes, radii, z_top):
    """Nearest t (Q,) of rays d[pix] against vertical cylinders (trunks from z = 0 to z_top); inf where none."""
    dr = d[pix]
    oc = o[:2] - axes
    a = np.maximum((dr[:, :2] ** 2).sum(1), 1e-12)
    b = (dr[:, :2] * oc).sum(1)
    disc = b * b - a * ((oc * oc).sum(1) - radii * radii)
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    z = o[2] + t * dr[:, 2]
    return np.where((disc >= 0) & (t > 1e-6) & (z >= 0) & (z <= z_top), t, np.inf).astype(F32)


def _render_offroad(cam_pose, rays, sun, scene: OffroadScene, look: Look, seed, size):
    R = quat_to_matrix(cam_pose[3:]).astype(F32)
    o = cam_pose[:3].astype(F32)
    d = rays @ R.T
    P = len(d)
    # Culling: objects in range, then only the pixels of their projected bounding boxes.
    # The last sphere and trunk are placeholders no ray can hit; they keep the per-frame arrays non-empty.
    s_near = np.flatnonzero(np.linalg.norm(scene.spheres[:-1, :2] - o[:2], axis=1) - scene.radii[:-1] < OFFROAD_VIEW_M)
    t_near = np.flatnonzero(np.linalg.norm(scene.trunks[:-1] - o[:2], axis=1) < OFFROAD_VIEW_M)
    s_near, t_near = np.r_[s_near, len(scene.radii) - 1], np.r_[t_near, len(scene.trunk_r) - 1]
    c, r = scene.spheres[s_near], scene.radii[s_near, None]
    s_obj, s_pix = _rect_pixels(*_sphere_rects((c - o) @ R, r[:, 0], size), size)
    t_sph, js = _nearest_hits(P, s_obj, s_pix, _sphere_hits(o, d, s_pix, c[s_obj], scene.radii[s_near][s_obj]))
    ax, tr, th = scene.trunks[t_near], scene.trunk_r[t_near, None], scene.trunk_h[t_near, None]
    lo = np.c_[ax - tr, np.zeros_like(tr)]
    t_obj, t_pix = _rect_pixels(*_box_rects(lo, np.c_[ax + tr, th], o, R, size), size)
    t_trk, jt = _nearest_hits(P, t_obj, t_pix, _trunk_hits(o, d, t_pix, ax[t_obj], tr[t_obj, 0], th[t_obj, 0]))
    down = d[:, 2] < -1e-6
    t_ground = np.where(down, -o[2] / np.where(down, d[:, 2], -1), np.inf).astype(F32)
    t = np.minimum(np.minimum(t_ground, t_sph), t_trk)
    g = np.flatnonzero(np.isfinite(t))  # surface pixels; the rest is sky
    tg, dg = t[g], d[g]
    hit = o + tg[:, None] * dg  # (G, 3)
    is_sph = tg == t_sph[g]
    is_trk = (tg == t_trk[g]) & ~is_sph
    js, jt = js[g], jt[g]
    normal = np.zeros_like(hit)
    normal[:, 2] = 1
    normal[is_sph] = (hit[is_sph] - c[js[is_sph]]) / r[js[is_sph]]
    normal[is_trk] = np.c_[(hit[is_trk, :2] - ax[jt[is_trk]]) / tr[jt[is_trk]], np.zeros(is_trk.sum(), F32)]
    # Field's palette: soil for the ground and the mounds, plant green for the canopies.
    nz = F32(0.6) * _value_noise(hit[:, 0], hit[:, 1], look.soil_freq[0], seed) + F32(0.4) * _value_noise(
        hit[:, 0], hit[:, 1], look.soil_freq[1], seed + 5)
    tex = (F32(0.7) + F32(0.5) * nz)[:, None]
    palette = np.stack([np.array(look.soil, F32),  # ground
                        np.array(ROCK, F32), np.array(look.soil, F32) * F32(1.08), np.array(look.plant, F32),
                        np.array(BARK, F32)])
    material = np.where(is_sph, 1 + scene.kinds[s_near][js], np.where(is_trk, 4, 0))
    lambert = np.clip(normal @ sun, 0, 1)
    # Shadows: one ray per sunlit surface point towards the sun against the nearest visible spheres.
    shadow = np.zeros(len(g), dtype=bool)
    lit = np.flatnonzero(lambert > 0)
    visible = np.flatnonzero(np.bincount(s_obj, minlength=len(c)))  # spheres with pixels in view
    if len(lit):
        dist = np.linalg.norm(c[visible] - o, axis=1) - r[visible, 0]
        casters = visible[np.argsort(dist)[:MAX_SHADOW_CASTERS]]
        p = hit[lit] + F32(1e-3) * normal[lit]  # (L, 3)
        cs, rs = c[casters], r[casters, 0]  # (K, 3), (K,)
        b = (p @ sun)[:, None] - (cs @ sun)[None]  # (L, K) (p - c) . sun
        cc = (p * p).sum(1)[:, None] - 2 * p @ cs.T + ((cs * cs).sum(1) - rs * rs)[None]  # |p - c|^2 - r^2
        shadow[lit] = ((b < 0) & (cc > 0) & (b * b > cc)).any(1)  # the sun ray from p enters the sphere
    colour = np.empty((P, 3), dtype=F32)
    sky = np.isinf(t)
    colour[sky] = _sky(d[sky], look)
    colour[g] = palette[material] * tex * _light(look, lambert, shadow)
    return colour.reshape(size, size, 3), t.reshape(size, size)


def _render_offroad_episode(out: Path, ep: int, settings: RenderSettings) -> None:
    rng = np.random.default_rng([settings.seed, ep, 2])
    n = settings.n_frames
    fine_s, fine_poses, _ = _base_trajectory(rng, n / FPS, 0.005, OFFROAD_MOTION)
    heading = rng.uniform(-np.pi, np.pi)  # the base's start heading in the world
    frames = np.round(np.arange(n) / FPS / 0.005).astype(np.int64)
    start = np.concatenate([[0.0, 0.0, 0.0], quat_from_euler(0.0, 0.0, heading)])
    cam_flu = compose(compose(start, fine_poses[frames]), OFFROAD_CAMERA)  # (n, 7)
    scene = _offroad_scene(rng, cam_flu[:, :2])
    sun = _sun(rng, FIELD_LOOK)
    size = settings.image_size
    rays = _camera_rays(size)
    noise_rng = np.random.default_rng([settings.seed, ep, 3])
    rgbs, depths = [], []
    for cam in cam_flu:
        colour, depth = _render_offroad(cam, rays, sun, scene, FIELD_LOOK, settings.seed + ep, size)
        rgbs.append(_frame_noise(noise_rng, colour))
        depths.append(np.where(np.isfinite(depth), depth, SKY_DEPTH_M).astype(np.float32))
    traj = out / "SynthOffroad" / "Data_diff" / f"P{ep:04d}"
    tartanground.write_trajectory(traj, tartanground.DEFAULT_CAMERA, rgbs, depths, ned_to_flu(cam_flu))


# ----------------------------------------------------------------------------------------------- one view
def view_renderer(domain: str, seed: int, image_size: int, clear_path_xy: np.ndarray | None = None):
    """A renderer of single views of one `domain` scene: base pose (7,) FLU -> (rgb (S, S, 3) uint8, depth (S, S) m).

    The scene, look, sun and camera mount are those of the rendered episodes (FIELD_CAMERA on the base for
    field and field_dusk, OFFROAD_CAMERA for offroad), drawn from `seed`. Offroad objects keep clear of
    `clear_path_xy` ((P, 2) world points, default the origin). Depth is the true z-depth (inf for sky); RGB
    carries the episodes' sensor noise.
    """
    if domain not in DOMAINS:
        raise ConversionError(f"domain {domain!r}: choose one of {DOMAINS}.")
    rng = np.random.default_rng([seed, 0, 3])
    look = LOOKS[domain]
    rays = _camera_rays(image_size)
    sun = _sun(rng, look)
    noise_rng = np.random.default_rng([seed, 0, 4])
    if domain == "offroad":
        path = np.zeros((1, 2)) if clear_path_xy is None else np.asarray(clear_path_xy, dtype=np.float64)
        scene = _offroad_scene(rng, path)
        draw = lambda base: _render_offroad(compose(base, OFFROAD_CAMERA), rays, sun, scene, look, seed, image_size)  # noqa: E731
    else:
        draw = lambda base: _render_field(compose(base, FIELD_CAMERA), rays, sun, look, seed, image_size)  # noqa: E731

    def render_view(base_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        colour, depth = draw(np.asarray(base_pose, dtype=np.float64))
        return _frame_noise(noise_rng, colour), np.asarray(depth, dtype=np.float32)

    return render_view


# ----------------------------------------------------------------------------------------------- API
def render(
    domain: str = "field",
    out_dir: str | Path = "synthetic_raw",
    n_episodes: int = 4,
    n_frames: int = 60,
    image_size: int = 64,
    seed: int = 0,
) -> Path:
    """Render `n_episodes` x `n_frames` raw frames of `domain` into `out_dir` in the real on-disk layout.

    Returns the folder to hand to the matching reader (`READER_OF_DOMAIN`: robolog for `field` and
    `field_dusk`, tartanground for `offroad`).
    Re-running with the same settings reuses a complete rendering; the folder appears only when complete.
    """
    if domain not in DOMAINS:
        raise ConversionError(f"--domain {domain!r}: choose one of {DOMAINS}.")
    if n_episodes < 1 or n_frames < 3 or image_size < 16:
        raise ConversionError(
            f"synthetic: need n_episodes >= 1, n_frames >= 3, image_size >= 16 (got {n_episodes}, {n_frames}, {image_size})."
        )
    settings = RenderSettings(domain, n_episodes, n_frames, image_size, seed)
    out = Path(out_dir).absolute()
    marker = out / MARKER
    if marker.is_file():
        if json.loads(marker.read_text()) == asdict(settings):
            return out
        raise ConversionError(
            f"{out}: holds a synthetic rendering with other settings ({marker.read_text().strip()}). "
            "Pass another raw folder or delete it."
        )
    if out.exists() and any(out.iterdir()):
        raise ConversionError(f"{out}: exists and is not a synthetic rendering; choose an empty raw folder.")
    from lerobot_depth_wm.common.safe_write import writing

    stage = out.parent / f".{out.name}.partial"
    with writing(out, what="raw folder", staging=stage):  # one renderer per folder; staging removed on failure
        if marker.is_file() and json.loads(marker.read_text()) == asdict(settings):
            return out  # rendered by the run that held the lock before us
        shutil.rmtree(stage, ignore_errors=True)
        stage.mkdir(parents=True)
        draw = _render_offroad_episode if domain == "offroad" else _render_field_episode
        for ep in range(n_episodes):
            draw(stage, ep, settings)
        (stage / MARKER).write_text(json.dumps(asdict(settings)))
        if out.exists():
            out.rmdir()
        os.rename(stage, out)
    return out
