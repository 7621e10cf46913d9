"""`synthetic`: built-in procedural scenes with true metric depth, written in the real on-disk layouts.

A numpy ray caster against analytic primitives (planes, spheres, cylinders), deterministic by seed:
- `field` (in-domain stand-in for the Aigen Element): crop rows (segmented horizontal cylinders along world x,
  0.76 m apart) on textured soil, sun with cast shadows, camera 0.8 m high pitched 35 degrees down on a slow
  unicycle robot straddling a row (0.5-0.9 m/s, 10 Hz). Written as **robolog** (16-bit PNG millimetre depth,
  0 = invalid beyond the 10 m stereo range and for ~1 % dropout pixels; odometry at 20 Hz; commands).
- `offroad` (out-of-domain stand-in for TartanGround): sand/grass ground with mounds, rocks and trees, camera
  0.45 m high pitched 10 degrees down, faster (1.2-2 m/s) winding motion with roll/pitch bobbing.
  Written as **TartanGround** (`SynthOffroad/Data_diff/P000k/`, float32 depth PNGs with sky at 1e4 m, NED poses).
The camera is a 90 degree pinhole (fx = fy = cx = cy = size / 2); the ground near the bottom edge of the image
is 0.4-0.6 m away (field) so the 0-1 m depth band the model uses is populated.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import compose, ned_to_flu, quat_from_euler
from dataset_conversion.sources import robolog, tartanground
from dataset_conversion.sources.base import Intrinsics

DOMAINS = ("field", "offroad")
READER_OF_DOMAIN = {"field": "robolog", "offroad": "tartanground"}
FPS = 10
MARKER = "render.json"
SKY_DEPTH_M = 1.0e4  # TartanGround's sky value
FIELD_STEREO_RANGE_M = 10.0  # field depth beyond this is invalid (0), like a stereo camera's range


@dataclass(frozen=True)
class RenderSettings:
    domain: str
    n_episodes: int
    n_frames: int
    image_size: int
    seed: int


# ----------------------------------------------------------------------------------------------- helpers
def _hash01(*ints: np.ndarray) -> np.ndarray:
    """Deterministic per-integer-tuple uniform numbers in [0, 1) (vectorised 32-bit integer hash)."""
    h = np.uint32(0x9E3779B9)
    for k, v in enumerate(ints):
        v = np.asarray(v).astype(np.int64).astype(np.uint32)
        h = (h ^ v) * np.uint32(0x85EBCA6B + 2 * k)
        h = h ^ (h >> np.uint32(13))
    h = h * np.uint32(0xC2B2AE35)
    h = h ^ (h >> np.uint32(16))
    return h.astype(np.float64) / 4294967296.0


def _value_noise(x: np.ndarray, y: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) at world coordinates (bilinear between hashed lattice values)."""
    gx, gy = x * scale, y * scale
    ix, iy = np.floor(gx), np.floor(gy)
    fx, fy = gx - ix, gy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    v00, v10 = _hash01(ix, iy, seed), _hash01(ix + 1, iy, seed)
    v01, v11 = _hash01(ix, iy + 1, seed), _hash01(ix + 1, iy + 1, seed)
    return (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy


def _camera_rays(size: int) -> np.ndarray:
    """(P, 3) ray directions in the camera body (FLU, x = optical axis), scaled so that x = 1 (t = z-depth)."""
    f = c = size / 2
    v, u = np.mgrid[0:size, 0:size] + 0.5
    return np.stack([np.ones(size * size), -(u.ravel() - c) / f, -(v.ravel() - c) / f], axis=1)


def _sphere_hits(o: np.ndarray, d: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest positive hit parameter t (P,) and sphere index (P,) of rays o + t d (inf where none)."""
    if len(centres) == 0:
        return np.full(len(d), np.inf), np.zeros(len(d), dtype=np.int64)
    oc = o[None, :] - centres  # (S, 3)
    a = np.einsum("pi,pi->p", d, d)[:, None]  # (P, 1)
    b = d @ oc.T  # (P, S) half of the linear term
    c = np.einsum("si,si->s", oc, oc) - radii**2  # (S,)
    disc = b * b - a * c[None, :]
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = (-b - sq) / a
    t = np.where(t > 1e-6, t, (-b + sq) / a)  # inside a sphere: far root
    t = np.where((disc >= 0) & (t > 1e-6), t, np.inf)
    idx = np.argmin(t, axis=1)
    return t[np.arange(len(d)), idx], idx


def _vcylinder_hits(o, d, centres_xy, radii, z_top):
    """Nearest hit of vertical cylinders (trunks from z=0 to z_top) -> (t, index)."""
    if len(centres_xy) == 0:
        return np.full(len(d), np.inf), np.zeros(len(d), dtype=np.int64)
    oc = o[None, :2] - centres_xy
    a = np.maximum((d[:, :2] ** 2).sum(1), 1e-12)[:, None]
    b = d[:, :2] @ oc.T
    c = (oc**2).sum(1) - radii**2
    disc = b * b - a * c[None, :]
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    z = o[2] + t * d[:, 2:3]
    t = np.where((disc >= 0) & (t > 1e-6) & (z >= 0) & (z <= z_top[None, :]), t, np.inf)
    idx = np.argmin(t, axis=1)
    return t[np.arange(len(d)), idx], idx


def _rotation_matrix(q: np.ndarray) -> np.ndarray:
    from dataset_conversion.poses import quat_to_matrix

    return quat_to_matrix(q)


# ----------------------------------------------------------------------------------------------- field
ROW_SPACING = 0.76
PLANT_PITCH = 0.30
PLANT_RADIUS = 0.12
PLANT_Z = 0.06  # axis height: plants are 0.18 m tall, half-buried cylinders
FIELD_CAMERA = (0.35, 0.0, 0.8, math.radians(35.0))  # x, y, z in the base, pitch down


ROW_CANDIDATES = 6  # rows tested per ray, in the order the ray crosses them (far grazing rows beyond: ground)


def _plant_at(row_ids: np.ndarray, x: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Is there a plant at (row, x)? -> (mask, plant id). Plants every PLANT_PITCH with hashed jitter/length."""
    k = np.round(x / PLANT_PITCH)
    centre = k * PLANT_PITCH + (_hash01(row_ids, k, seed) - 0.5) * 0.08
    half = 0.07 + 0.05 * _hash01(row_ids, k, seed + 1)
    return np.abs(x - centre) < half, k.astype(np.int64)


def _row_hits(o: np.ndarray, d: np.ndarray, t_ground: np.ndarray, seed: int):
    """Nearest plant hit per ray: (t (P,), row id (P,), plant id (P,)), t = inf where none.

    Rows are cylinders along world x (axis y = row * ROW_SPACING, z = PLANT_Z). A ray can only hit them while
    it is inside the layer |z - PLANT_Z| <= PLANT_RADIUS; the rows it can meet there are the few it sweeps
    across laterally, tested in order (ROW_CANDIDATES per ray instead of every row).
    """
    P = len(d)
    dz = np.where(np.abs(d[:, 2]) < 1e-9, -1e-9, d[:, 2])
    t_top = (PLANT_Z + PLANT_RADIUS - o[2]) / dz
    t_in = np.where(o[2] > PLANT_Z + PLANT_RADIUS, t_top, 0.0)
    valid = (t_in >= 0) & (dz < 0) | (o[2] <= PLANT_Z + PLANT_RADIUS)
    y_in = o[1] + t_in * d[:, 1]
    step = np.where(d[:, 1] >= 0, 1, -1)
    k0 = np.round(y_in / ROW_SPACING).astype(np.int64) - step  # one row behind the entry point
    ks = k0[:, None] + step[:, None] * np.arange(ROW_CANDIDATES)[None]  # (P, M) candidate rows
    oy = o[1] - ks * ROW_SPACING  # (P, M)
    oz = o[2] - PLANT_Z
    a = np.maximum(d[:, 1] ** 2 + d[:, 2] ** 2, 1e-12)[:, None]
    b = d[:, 1:2] * oy + d[:, 2:3] * oz
    c = oy**2 + oz**2 - PLANT_RADIUS**2
    disc = b * b - a * c
    hit_any = (disc >= 0) & valid[:, None]
    sq = np.sqrt(np.maximum(disc, 0))
    t_all = np.full((P, 2 * ROW_CANDIDATES), np.inf)
    plant_all = np.zeros((P, 2 * ROW_CANDIDATES), dtype=np.int64)
    for r, root in enumerate((-1.0, 1.0)):  # near wall, then the far wall seen through a gap between plants
        t = (-b + root * sq) / a
        pi, mi = np.nonzero(hit_any & (t > 1e-6) & (t < t_ground[:, None]))
        tt = t[pi, mi]
        present, plant = _plant_at(ks[pi, mi], o[0] + tt * d[pi, 0], seed)
        cols = mi + r * ROW_CANDIDATES
        t_all[pi[present], cols[present]] = tt[present]
        plant_all[pi[present], cols[present]] = plant[present]
    j = np.argmin(t_all, axis=1)
    rows = np.arange(P)
    best_t, best_row, best_plant = t_all[rows, j], ks[rows, j % ROW_CANDIDATES], plant_all[rows, j]
    return best_t, best_row, best_plant


def _row_shadow(points: np.ndarray, sun: np.ndarray, seed: int) -> np.ndarray:
    """Ground points (G, 3) shadowed by a plant: follow the sun ray to the row-axis height, test the nearest row."""
    t = (PLANT_Z - points[:, 2]) / sun[2]  # where the sun ray is at the axis height
    y = points[:, 1] + t * sun[1]
    x = points[:, 0] + t * sun[0]
    k = np.round(y / ROW_SPACING)
    # Perpendicular distance (in the y-z plane) from the row axis to the sun ray.
    dist = np.abs(y - k * ROW_SPACING) * abs(sun[2]) / math.hypot(sun[1], sun[2])
    near = dist < PLANT_RADIUS
    present, _ = _plant_at(k.astype(np.int64), x, seed)
    return near & present


def _render_field(cam_pose: np.ndarray, rays: np.ndarray, sun: np.ndarray, seed: int, size: int):
    R = _rotation_matrix(cam_pose[3:])
    o = cam_pose[:3]
    d = rays @ R.T  # (P, 3) world directions; t along them is the z-depth
    down = d[:, 2] < -1e-9
    t_ground = np.where(down, -o[2] / np.where(down, d[:, 2], -1.0), np.inf)
    t_plant, row, plant = _row_hits(o, d, t_ground, seed)
    t = np.minimum(t_ground, t_plant)
    hit = o[None] + np.where(np.isfinite(t), t, 0)[:, None] * d
    is_plant = t_plant < t_ground

    # Soil: two octaves of value noise + furrows along the rows.
    soil_n = 0.6 * _value_noise(hit[:, 0], hit[:, 1], 6.0, seed) + 0.4 * _value_noise(hit[:, 0], hit[:, 1], 40.0, seed + 7)
    furrow = 0.5 + 0.5 * np.cos(2 * np.pi * hit[:, 1] / ROW_SPACING + np.pi)
    soil = np.array([0.45, 0.33, 0.22])[None] * (0.7 + 0.5 * soil_n[:, None]) * (0.85 + 0.15 * furrow[:, None])
    # Plants: per-plant green, leafy stripes.
    tone = _hash01(row, plant, seed + 3)[:, None]
    leaf = 0.8 + 0.2 * np.sin(hit[:, 0:1] * 90 + hit[:, 2:3] * 60)
    plant_col = (np.array([0.18, 0.45, 0.12])[None] + tone * np.array([0.10, 0.12, 0.02])[None]) * leaf
    normal_plant = np.stack([np.zeros(len(d)), hit[:, 1] - row * ROW_SPACING, hit[:, 2] - PLANT_Z], 1) / PLANT_RADIUS
    normal = np.where(is_plant[:, None], normal_plant, np.array([0.0, 0.0, 1.0])[None])
    lambert = np.clip(normal @ sun, 0, 1)
    shadow = np.zeros(len(d), dtype=bool)
    ground = ~is_plant & np.isfinite(t)
    shadow[ground] = _row_shadow(hit[ground], sun, seed)
    light = 0.35 + 0.75 * lambert * (~shadow)
    colour = np.where(is_plant[:, None], plant_col, soil) * light[:, None]
    up = np.clip(d[:, 2:3] / np.linalg.norm(d, axis=1, keepdims=True), 0, 1)
    sky = np.array([0.55, 0.70, 0.92])[None] * (0.8 + 0.2 * up)
    colour = np.where(np.isfinite(t)[:, None], colour, sky)
    return colour.reshape(size, size, 3), t.reshape(size, size)


def _field_episode(rng: np.random.Generator, n_frames: int):
    """Unicycle base trajectory straddling a crop row: fine-time samples (t_ns, poses (M, 7)), commands."""
    duration = (n_frames + 2) / FPS
    dt = 0.001
    ts = np.arange(0, duration + 0.2, dt)
    v0 = rng.uniform(0.5, 0.9)
    v = v0 + 0.05 * np.sin(2 * np.pi * ts / rng.uniform(3, 6))
    w = 0.12 * np.sin(2 * np.pi * ts / rng.uniform(2.5, 5) + rng.uniform(0, 6.28)) + rng.normal(0, 0.01)
    yaw = rng.uniform(-0.05, 0.05) + np.cumsum(w) * dt
    x = rng.uniform(0, 3) + np.cumsum(v * np.cos(yaw)) * dt
    y = np.round(rng.uniform(-3, 3) / ROW_SPACING) * ROW_SPACING + rng.normal(0, 0.03) + np.cumsum(v * np.sin(yaw)) * dt
    q = quat_from_euler(np.zeros_like(yaw), np.zeros_like(yaw), yaw)
    poses = np.concatenate([np.stack([x, y, np.zeros_like(x)], 1), q], 1)
    return (ts * 1e9).astype(np.int64), poses, np.stack([v, np.zeros_like(v), w], 1)


def _sample(fine_ns, fine, query_ns):
    idx = np.clip(np.searchsorted(fine_ns, query_ns), 0, len(fine_ns) - 1)
    return fine[idx]


def _render_field_episode(out: Path, ep: int, settings: RenderSettings) -> None:
    rng = np.random.default_rng([settings.seed, ep, 1])
    fine_ns, fine_poses, fine_cmd = _field_episode(rng, settings.n_frames)
    t0 = 1_700_000_000_000_000_000 + ep * 10**12  # a realistic epoch clock
    frame_ns = ((np.arange(settings.n_frames) + 0.5) * 1e8 + rng.uniform(-2e6, 2e6, settings.n_frames)).astype(np.int64)
    odom_ns = np.arange(0, int(fine_ns[-1] - 1e8), int(5e7), dtype=np.int64)  # 20 Hz
    cmd_ns = np.arange(0, int(fine_ns[-1] - 1e8), int(1e8), dtype=np.int64) + int(3e6)  # 10 Hz
    sun_el, sun_az = rng.uniform(0.5, 1.1), rng.uniform(0, 2 * np.pi)
    sun = np.array([math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az), math.sin(sun_el)])
    cx, cy, cz, pitch = FIELD_CAMERA
    T_bc = np.concatenate([[cx, cy, cz], quat_from_euler(0.0, pitch, 0.0)])
    size = settings.image_size
    rays = _camera_rays(size)
    rgbs, depths = [], []
    for i, t_ns in enumerate(frame_ns):
        cam = compose(_sample(fine_ns, fine_poses, t_ns), T_bc)
        colour, depth = _render_field(cam, rays, sun, settings.seed, size)
        noise = np.random.default_rng([settings.seed, ep, i]).normal(0, 0.01, colour.shape)
        rgbs.append((np.clip(colour + noise, 0, 1) * 255).astype(np.uint8))
        mm = np.where(np.isfinite(depth) & (depth < FIELD_STEREO_RANGE_M), np.rint(depth * 1000), 0)
        dropout = np.random.default_rng([settings.seed, ep, i, 2]).random(depth.shape) < 0.01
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
        commands=(cmd_ns + t0, _sample(fine_ns, fine_cmd, cmd_ns)),
        T_base_camera=T_bc.tolist(),
    )


# ----------------------------------------------------------------------------------------------- offroad
OFFROAD_CAMERA_Z = 0.45
OFFROAD_PITCH = math.radians(10.0)


def _offroad_scene(rng: np.random.Generator, path_xy: np.ndarray):
    """Rocks (spheres), mounds (big buried spheres) and trees (trunk cylinders + canopy spheres) off the path."""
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
    return spheres, radii, kinds, trees, np.full(len(trees), 0.18), np.full(len(trees), 3.0)


OFFROAD_VIEW_M = 18.0  # objects farther than this are not drawn (rendering cost); sky/ground behind them
MAX_SPHERES, MAX_TRUNKS, MAX_SHADOW_CASTERS = 32, 12, 8


def _visible(o: np.ndarray, fwd: np.ndarray, centres_xy: np.ndarray, radii: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k nearest objects inside the 90 degree view cone (with their angular size) and range."""
    rel = centres_xy - o[:2]
    dist = np.linalg.norm(rel, axis=1)
    heading = fwd[:2] / max(np.linalg.norm(fwd[:2]), 1e-9)
    cos_b = (rel @ heading) / np.maximum(dist, 1e-9)
    half_angle = np.pi / 4 + np.arcsin(np.clip(radii / np.maximum(dist, 1e-9), 0, 1)) + 0.1
    ok = ((np.arccos(np.clip(cos_b, -1, 1)) < half_angle) | (dist < radii + 0.5)) & (dist - radii < OFFROAD_VIEW_M)
    idx = np.flatnonzero(ok)
    return idx[np.argsort(dist[idx] - radii[idx])[:k]]


def _render_offroad(cam_pose, rays, sun, scene, seed, size):
    spheres, radii, kinds, trunks, trunk_r, trunk_h = scene
    R = _rotation_matrix(cam_pose[3:])
    o = cam_pose[:3]
    d = rays @ R.T
    fwd = R[:, 0]
    s_idx = _visible(o, fwd, spheres[:, :2], radii, MAX_SPHERES)
    t_idx = _visible(o, fwd, trunks, trunk_r + 0.5, MAX_TRUNKS)
    t_ground = np.where(d[:, 2] < -1e-9, -o[2] / np.where(d[:, 2] < -1e-9, d[:, 2], -1.0), np.inf)
    t_sph, js = _sphere_hits(o, d, spheres[s_idx], radii[s_idx])
    t_trk, jt = _vcylinder_hits(o, d, trunks[t_idx], trunk_r[t_idx], trunk_h[t_idx])
    t = np.minimum(np.minimum(t_ground, t_sph), t_trk)
    hit = o[None] + np.where(np.isfinite(t), t, 0)[:, None] * d
    which = np.select([t == t_sph, t == t_trk], [1, 2], 0)  # 0 ground, 1 sphere, 2 trunk
    kind = kinds[s_idx][js] if len(s_idx) else np.zeros(len(d), int)
    n_sph = (hit - spheres[s_idx][js]) / radii[s_idx][js][:, None] if len(s_idx) else np.zeros_like(hit)
    n_trk = np.zeros_like(hit)
    if len(t_idx):
        n_trk[:, :2] = (hit[:, :2] - trunks[t_idx][jt]) / trunk_r[t_idx][jt][:, None]
    normal = np.select([which[:, None] == 1, which[:, None] == 2], [n_sph, n_trk], np.array([[0.0, 0.0, 1.0]]))
    nz = _value_noise(hit[:, 0], hit[:, 1], 3.0, seed) * 0.6 + _value_noise(hit[:, 0], hit[:, 1], 25.0, seed + 5) * 0.4
    ground = np.array([0.72, 0.62, 0.40])[None] * (0.65 + 0.5 * nz[:, None])  # dry grass / sand
    rock = np.array([0.50, 0.50, 0.52])[None] * (0.7 + 0.4 * nz[:, None])
    mound = np.array([0.55, 0.52, 0.30])[None] * (0.7 + 0.5 * nz[:, None])
    canopy = np.array([0.20, 0.32, 0.16])[None] * (0.7 + 0.5 * nz[:, None])
    bark = np.array([0.30, 0.22, 0.15])[None] * np.ones((len(d), 1))
    sph_col = np.select([kind[:, None] == 0, kind[:, None] == 1], [rock, mound], canopy)
    colour = np.select([which[:, None] == 1, which[:, None] == 2], [sph_col, bark], ground)
    lambert = np.clip((normal * sun).sum(1), 0, 1)
    # Shadows: one ray per surface point towards the sun against nearby spheres.
    shadow = np.zeros(len(d), dtype=bool)
    g = np.flatnonzero(np.isfinite(t))
    if len(g) and len(s_idx):
        near = s_idx[:MAX_SHADOW_CASTERS]
        if len(near):
            for gi in np.array_split(g, max(1, len(g) // 4096)):
                oc = hit[gi][:, None, :] + 1e-3 * normal[gi][:, None, :] - spheres[near][None]
                b = oc @ sun
                c = (oc**2).sum(2) - radii[near][None] ** 2
                disc = b * b - c
                shadow[gi] = ((disc > 0) & ((-b + np.sqrt(np.maximum(disc, 0))) > 1e-3) & (c > 0) & (b < 0)).any(1)
    light = 0.4 + 0.7 * lambert * (~shadow)
    colour = colour * light[:, None]
    up = np.clip(d[:, 2:3] / np.linalg.norm(d, axis=1, keepdims=True), 0, 1)
    sky = np.array([0.80, 0.75, 0.65])[None] * (1 - up) + np.array([0.45, 0.60, 0.85])[None] * up
    colour = np.where(np.isfinite(t)[:, None], colour, sky)
    return colour.reshape(size, size, 3), t.reshape(size, size)


def _render_offroad_episode(out: Path, ep: int, settings: RenderSettings) -> None:
    rng = np.random.default_rng([settings.seed, ep, 2])
    n = settings.n_frames
    ts = np.arange(n) / FPS
    v = rng.uniform(1.2, 2.0) + 0.2 * np.sin(2 * np.pi * ts / rng.uniform(4, 8))
    w = 0.35 * np.sin(2 * np.pi * ts / rng.uniform(3, 7) + rng.uniform(0, 6.28))
    fine = 20  # integration substeps per frame
    w_f, v_f = np.repeat(w, fine), np.repeat(v, fine)
    yaw_f = rng.uniform(-np.pi, np.pi) + np.cumsum(w_f) / (FPS * fine)
    x_f = np.cumsum(v_f * np.cos(yaw_f)) / (FPS * fine)
    y_f = np.cumsum(v_f * np.sin(yaw_f)) / (FPS * fine)
    yaw, x, y = yaw_f[::fine], x_f[::fine], y_f[::fine]
    roll = 0.03 * np.sin(2 * np.pi * ts / 0.9 + rng.uniform(0, 6))
    pitch = OFFROAD_PITCH + 0.03 * np.sin(2 * np.pi * ts / 0.7 + rng.uniform(0, 6))
    z = OFFROAD_CAMERA_Z + 0.02 * np.sin(2 * np.pi * ts / 0.5)
    cam_flu = np.concatenate([np.stack([x, y, z], 1), quat_from_euler(roll, pitch, yaw)], 1)
    scene = _offroad_scene(rng, np.stack([x, y], 1))
    sun_el, sun_az = rng.uniform(0.4, 1.0), rng.uniform(0, 2 * np.pi)
    sun = np.array([math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az), math.sin(sun_el)])
    size = settings.image_size
    rays = _camera_rays(size)
    rgbs, depths = [], []
    for i in range(n):
        colour, depth = _render_offroad(cam_flu[i], rays, sun, scene, settings.seed + ep, size)
        noise = np.random.default_rng([settings.seed, ep, i]).normal(0, 0.012, colour.shape)
        rgbs.append((np.clip(colour + noise, 0, 1) * 255).astype(np.uint8))
        depths.append(np.where(np.isfinite(depth), depth, SKY_DEPTH_M).astype(np.float32))
    traj = out / "SynthOffroad" / "Data_diff" / f"P{ep:04d}"
    tartanground.write_trajectory(traj, tartanground.DEFAULT_CAMERA, rgbs, depths, ned_to_flu(cam_flu))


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

    Returns the folder to hand to the matching reader (robolog for `field`, tartanground for `offroad`).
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
    stage = out.parent / f".{out.name}.partial"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    draw = _render_field_episode if domain == "field" else _render_offroad_episode
    for ep in range(n_episodes):
        draw(stage, ep, settings)
    (stage / MARKER).write_text(json.dumps(asdict(settings)))
    if out.exists():
        out.rmdir()
    os.rename(stage, out)
    return out
