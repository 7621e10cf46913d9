"""Visual-odometry linear probe on frozen features (seed paper, Sec. 3 "frozen-embedding VO probe").

Definition (what results.json / report.md call "VO probe MSE"):
  - pairs     frames t and t+k of the SAME episode (k = `vo_gap`, default 1: consecutive dataset frames);
  - features  x_t = [z_t, z_{t+k}] (2D,): frozen encoder embeddings (projector outputs) of both frames; the
    sanity rows below use other per-frame features with the same pairs, splits, ridge and CV;
  - target    y_t = delta_pose over k steps (6,): the camera motion T_t^-1 T_{t+k}, composed in SE(3) from the
    dataset's per-step delta_pose (never summed), as dx dy dz droll dpitch dyaw (ZYX angles), standardised
    per dimension with the probe-training split's mean and std; dimensions that are constant on the training
    split (e.g. dz, droll, dpitch of a ground robot) carry no signal and are excluded (listed in the result);
  - model     closed-form ridge regression on features standardised with the training split's statistics,
    W = (X^T X + lambda I)^-1 X^T Y with an unpenalised intercept;
  - lambda    chosen on the probe-training split only, by episode-grouped K-fold cross-validation
    (whole episodes per fold; contiguous frame blocks when the split has a single episode);
  - CV skill  1 - CV MSE(chosen lambda) / CV MSE(predicting the training folds' mean), on the same folds:
    1 = motion decoded exactly, ~0 or below = no linear ego-motion signal in the features;
  - held-out skill  1 - test MSE / test MSE of predicting the probe-training mean (interval by bootstrap);
  - metric    mean squared error over held-out pairs and target dimensions (standardised units), with an
    episode-level bootstrap interval; `planar_mse` averages only dx, dy, dyaw (the headline: planar motion);
    also in the original units (`mse_raw`) and per dimension (`mse_per_dim`). Training and test episodes are
    disjoint: no frame of a training episode is ever in the test set;
  - re-centred  `mse_recentred` / `planar_mse_recentred`: the same errors after removing, per dimension, the
    mean error over the evaluated pairs (equivalently: target and prediction each re-centred on that
    dataset's own mean), so another domain's mean speed does not count, only how motion within it is tracked.

Sanity rows (report.md "VO probe sanity"), all through the same fit:
  - oracle      per-frame observation.state (the odometry pose T_0^-1 T_t); pair feature = state_{t+k}
    expressed in the frame of state_t, M = T_t^-1 T_{t+k}, as [translation (3), rotation matrix (9), ZYX
    angles (3)]. The camera's delta_pose is T_bc^-1 M T_bc for a fixed body-camera extrinsic T_bc: its
    translation is linear in M's translation and rotation entries, its angles linear to first order, so a
    correct pipeline gives skill ~1 in domain. (The literal [state_t, state_{t+k}] is not linear in the target
    once the heading varies within an episode.) Fit on one dataset and tested on another, the oracle is only
    ~1 when both share the body-camera extrinsic: a different camera height or pitch changes the map.
  - raw pixels  PCA (top `RAW_PIXEL_COMPONENTS` = 64 components of RGB frames resized to `RAW_PIXEL_SIZE` =
    32 px, fit on the probe-training episodes only, at most 4000 of their frames); pair feature =
    [p_t, p_{t+k}, p_{t+k} - p_t];
  - untrained   the same policy architecture, randomly initialised (seed `UNTRAINED_SEED`), through the same
    encode path; one row per distinct architecture (encoder type, input size, every parameter's name and
    shape: models differing only in training settings or weights share it; a DINOv2 reference's twin is a
    randomly initialised DINOv2 of the same size);
  - DINOv2 CLS  a frozen DINOv2 reference probed on its backbone's CLS token (as the seed paper does), next
    to its trained-projector row (the model's own row).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dataset_conversion.poses import euler_from_matrix  # (..., 3, 3) -> roll pitch yaw, the dataset's convention
from lerobot_depth_wm.common.errors import DepthWMError
from lerobot_depth_wm.eval.stats import Estimate, group_bootstrap

DEFAULT_LAMBDAS = tuple(10.0**p for p in range(-3, 7))  # on standardised features (diag(X^T X) ~ n)
DEFAULT_TEST_FRACTION = 0.2
DEFAULT_CV_FOLDS = 5
DEFAULT_GAP = 1
# A target dimension whose std on the probe-training split is below this (0.1 mm or 0.1 mrad per frame: below
# any odometry's noise) is treated as constant and excluded: standardising by float32 round-off (e.g. the
# dpitch of a rigid camera on flat ground, ~1e-6) would multiply any other domain's error by 1e10.
CONSTANT_STD = 1e-4
DELTA_POSE_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")
PLANAR_DIMS = (0, 1, 5)  # dx, dy, dyaw
RAW_PIXEL_SIZE = 32
RAW_PIXEL_COMPONENTS = 64
RAW_PIXEL_MAX_FIT = 4000  # frames the PCA is fit on (seeded subsample beyond)
UNTRAINED_SEED = 0
PAIR_MODES = ("concat", "concat_diff", "relative_pose")


class ProbeError(DepthWMError, ValueError):
    """The VO probe cannot be fit (too few episodes or pairs, mismatched inputs)."""


@dataclass
class ProbeSplit:
    """Frame-level inputs of one split, in dataset order (sorted by episode, then frame).

    Args:
        latents: (n, F) per-frame features (frozen embeddings, PCA coefficients or 7-d states).
        delta_pose: (n, 6) body-frame motion from each frame to the next.
        episode_index: (n,) episode of each frame.
        name: the dataset the split comes from (episodes of different datasets never coincide).
        pair_mode: how two frames' features make one probe input: "concat" [f_t, f_t+k], "concat_diff"
            [f_t, f_t+k, f_t+k - f_t], "relative_pose" (7-d poses; see `relative_pose_features`).
    """

    latents: np.ndarray
    delta_pose: np.ndarray
    episode_index: np.ndarray
    name: str = ""
    pair_mode: str = "concat"

    def __post_init__(self):
        if self.pair_mode not in PAIR_MODES:
            raise ValueError(f"pair_mode {self.pair_mode!r}: choose from {PAIR_MODES}")

    def select(self, episodes) -> "ProbeSplit":
        keep = np.isin(self.episode_index, np.asarray(list(episodes)))
        return ProbeSplit(self.latents[keep], self.delta_pose[keep], self.episode_index[keep], self.name, self.pair_mode)


@dataclass
class VOProbeResult:
    mse: Estimate
    lam: float
    cv_mse: dict[float, float]
    cv_mse_mean: float  # the same folds, predicting each training fold's mean
    target_dims: list[int]
    train: tuple[str, list[int]]
    test: tuple[str, list[int]]
    n_train_pairs: int
    extra: dict = field(default_factory=dict)

    @property
    def cv_skill(self) -> float:
        """1 - CV MSE of the chosen ridge / CV MSE of the mean predictor (see the module docstring)."""
        return 1.0 - self.cv_mse[self.lam] / self.cv_mse_mean

    def to_dict(self) -> dict:
        return {
            "mse": self.mse.to_dict(),
            "lambda": self.lam,
            "cv_mse": {f"{k:g}": v for k, v in self.cv_mse.items()},
            "cv_mse_mean_predictor": self.cv_mse_mean,
            "cv_skill": self.cv_skill,
            "target_dims": self.target_dims,
            "train_dataset": self.train[0],
            "train_episodes": self.train[1],
            "test_dataset": self.test[0],
            "test_episodes": self.test[1],
            "n_train_pairs": self.n_train_pairs,
            **self.extra,
        }


# ----------------------------------------------------------------------------------------------- SE(3)
def euler_to_matrix(angles: np.ndarray) -> np.ndarray:
    """(..., 3) intrinsic Z-Y-X `roll pitch yaw` -> (..., 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = np.moveaxis(np.asarray(angles, np.float64), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw quaternions (normalised here) -> (..., 3, 3)."""
    q = np.asarray(q, np.float64)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def compose_delta_poses(delta_pose: np.ndarray, t: np.ndarray, k: int) -> np.ndarray:
    """(n, 6) per-step motions, (m,) start rows -> (m, 6) motion over k steps, M_t M_t+1 ... M_t+k-1 in SE(3)."""
    d = np.asarray(delta_pose, np.float64)
    R = euler_to_matrix(d[t, 3:])  # (m, 3, 3)
    p = d[t, :3].copy()  # (m, 3)
    for j in range(1, k):
        p = p + np.einsum("mij,mj->mi", R, d[t + j, :3])
        R = R @ euler_to_matrix(d[t + j, 3:])
    return np.concatenate([p, euler_from_matrix(R)], axis=1)


def relative_pose_features(state_t: np.ndarray, state_tk: np.ndarray) -> np.ndarray:
    """(m, 7), (m, 7) poses `x y z qx qy qz qw` -> (m, 15) M = T_t^-1 T_t+k: [translation, R (row-major), ZYX]."""
    R_t, R_tk = quat_to_matrix(state_t[:, 3:]), quat_to_matrix(state_tk[:, 3:])
    R_rel = np.swapaxes(R_t, -1, -2) @ R_tk  # (m, 3, 3)
    p_rel = np.einsum("mji,mj->mi", R_t, np.asarray(state_tk[:, :3], np.float64) - state_t[:, :3])  # R_t^T dp
    return np.concatenate([p_rel, R_rel.reshape(-1, 9), euler_from_matrix(R_rel)], axis=1)


# ----------------------------------------------------------------------------------------------- pairs
def gap_pairs(episode_index: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Indices (t, t+k) of frames k apart in the same episode (rows sorted by episode, then frame)."""
    episode_index = np.asarray(episode_index)
    if k < 1:
        raise ProbeError(f"--vo-gap {k}: the frame gap must be >= 1.")
    t = np.flatnonzero(episode_index[:-k] == episode_index[k:]) if len(episode_index) > k else np.zeros(0, int)
    return t, t + k


def consecutive_pairs(episode_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (t, t+1) of consecutive frames that belong to the same episode."""
    return gap_pairs(episode_index, 1)


def pair_features(split: ProbeSplit, k: int = DEFAULT_GAP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X (m, F'), Y (m, 6), pair episode (m,)) for every within-episode pair of frames k apart."""
    t, tk = gap_pairs(split.episode_index, k)
    a, b = split.latents[t].astype(np.float64), split.latents[tk].astype(np.float64)
    if split.pair_mode == "relative_pose":
        x = relative_pose_features(a, b)
    elif split.pair_mode == "concat_diff":
        x = np.concatenate([a, b, b - a], axis=1)
    else:
        x = np.concatenate([a, b], axis=1)
    return x, compose_delta_poses(split.delta_pose, t, k), split.episode_index[t]


def split_episodes(episodes, test_fraction: float = DEFAULT_TEST_FRACTION, seed: int = 0) -> tuple[list[int], list[int]]:
    """Disjoint (train, test) episode lists; at least one episode in each. Needs >= 2 episodes."""
    episodes = sorted(int(e) for e in set(np.asarray(episodes).tolist()))
    if len(episodes) < 2:
        raise ProbeError(
            f"The VO probe needs at least 2 episodes to hold one out, got {len(episodes)}. Convert more "
            "episodes, or fit the probe on another dataset with --probe-train."
        )
    rng = np.random.default_rng(seed)
    order = rng.permutation(episodes)
    n_test = min(len(episodes) - 1, max(1, int(round(test_fraction * len(episodes)))))
    return sorted(order[n_test:].tolist()), sorted(order[:n_test].tolist())


# ----------------------------------------------------------------------------------------------- raw pixels
class PixelPCA:
    """Top principal components of flattened frames, fit on (at most `RAW_PIXEL_MAX_FIT` of) the probe-training
    frames only."""

    def __init__(self, frames: np.ndarray, n_components: int = RAW_PIXEL_COMPONENTS, seed: int = 0):
        """frames: (n, P) flattened uint8 pixels."""
        if len(frames) > RAW_PIXEL_MAX_FIT:  # a seeded subsample bounds the SVD's cost on long datasets
            frames = frames[np.sort(np.random.default_rng(seed).choice(len(frames), RAW_PIXEL_MAX_FIT, replace=False))]
        x = np.asarray(frames, np.float64) / 255.0
        self.mean = x.mean(axis=0)  # (P,)
        _, _, vt = np.linalg.svd(x - self.mean, full_matrices=False)
        self.components = vt[:n_components]  # (c, P)

    def transform(self, frames: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """(n, P) uint8 -> (n, c) float32 coefficients."""
        out = [((np.asarray(frames[lo : lo + chunk], np.float64) / 255.0 - self.mean) @ self.components.T)
               for lo in range(0, len(frames), chunk)]
        return np.concatenate(out).astype(np.float32) if out else np.zeros((0, len(self.components)), np.float32)


def _standardiser(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = a.mean(axis=0)
    std = a.std(axis=0)
    return mean, np.where(std < CONSTANT_STD, 1.0, std)


def _ridge_path(x: np.ndarray, y: np.ndarray, lambdas) -> list[tuple[np.ndarray, ...]]:
    """Fit ridge for every lambda on (already target-standardised) y. Returns [(W, x_mean, x_std, y_mean)]."""
    x_mean, x_std = _standardiser(x)
    xs = (x - x_mean) / x_std
    yc = y - y.mean(axis=0)
    evals, evecs = np.linalg.eigh(xs.T @ xs)  # one decomposition for the whole lambda path
    proj = evecs.T @ (xs.T @ yc)
    return [(evecs @ (proj / (evals[:, None] + lam)), x_mean, x_std, y.mean(axis=0)) for lam in lambdas]


def _predict(model, x: np.ndarray) -> np.ndarray:
    w, x_mean, x_std, y_mean = model
    return ((x - x_mean) / x_std) @ w + y_mean


def _cv_folds(groups: np.ndarray, n_folds: int) -> list[np.ndarray]:
    """Boolean validation masks: whole episodes per fold, or contiguous blocks for a single episode."""
    labels = np.unique(groups)
    if len(labels) >= 2:
        k = min(n_folds, len(labels))
        fold_of = {g: i % k for i, g in enumerate(labels)}
        assign = np.array([fold_of[g] for g in groups])
    else:
        k = min(n_folds, max(2, len(groups) // 10))
        assign = np.minimum(np.arange(len(groups)) * k // max(len(groups), 1), k - 1)
    return [assign == i for i in range(k)]


def select_lambda(
    x, y, groups, lambdas=DEFAULT_LAMBDAS, n_folds: int = DEFAULT_CV_FOLDS
) -> tuple[float, dict[float, float], float]:
    """Lambda with the lowest episode-grouped cross-validated MSE on the training split.

    Returns (lambda, CV MSE per lambda, CV MSE of predicting each training fold's mean on the same folds).
    """
    scores = np.zeros(len(lambdas))
    mean_score = 0.0
    for val in _cv_folds(groups, n_folds):
        models = _ridge_path(x[~val], y[~val], lambdas)
        for i, model in enumerate(models):
            scores[i] += np.mean((_predict(model, x[val]) - y[val]) ** 2) * val.sum()
        mean_score += np.mean((y[~val].mean(axis=0) - y[val]) ** 2) * val.sum()
    scores /= len(groups)
    lam = float(lambdas[int(np.argmin(scores))])
    return lam, {float(l): float(s) for l, s in zip(lambdas, scores)}, float(mean_score / len(groups))


def _dim_names(dims) -> list[str]:
    return [DELTA_POSE_NAMES[d] if d < len(DELTA_POSE_NAMES) else f"dim{d}" for d in dims]


def fit_and_evaluate(
    train: ProbeSplit,
    test: ProbeSplit,
    *,
    gap: int = DEFAULT_GAP,
    lambdas=DEFAULT_LAMBDAS,
    n_folds: int = DEFAULT_CV_FOLDS,
    n_bootstrap: int = 1000,
    seed: int = 0,
) -> VOProbeResult:
    """Fit the probe on `train` (lambda by grouped CV on `train`) and report its MSE on `test`."""
    train_eps = sorted(set(np.asarray(train.episode_index).tolist()))
    test_eps = sorted(set(np.asarray(test.episode_index).tolist()))
    if train.name == test.name and set(train_eps) & set(test_eps):
        raise ProbeError(
            f"VO probe split of dataset {train.name!r}: episodes {sorted(set(train_eps) & set(test_eps))} are in "
            "both the training and the test split. Hold out whole episodes."
        )
    x_tr, y_tr, g_tr = pair_features(train, gap)
    x_te, y_te, g_te = pair_features(test, gap)
    if len(x_tr) < 4 or len(x_te) < 1:
        raise ProbeError(
            f"VO probe (gap {gap}): {len(x_tr)} training pairs ({train.name!r}) and {len(x_te)} test pairs "
            f"({test.name!r}); need >= 4 and >= 1. Use longer or more episodes, or a smaller --vo-gap."
        )
    y_mean, y_std = y_tr.mean(axis=0), y_tr.std(axis=0)
    dims = [int(d) for d in np.flatnonzero(y_std >= CONSTANT_STD)]
    if not dims:
        raise ProbeError(f"VO probe: every delta_pose dimension is constant on {train.name!r}; nothing to regress.")
    y_tr_s = (y_tr[:, dims] - y_mean[dims]) / y_std[dims]
    y_te_s = (y_te[:, dims] - y_mean[dims]) / y_std[dims]
    lam, cv, cv_mean = select_lambda(x_tr, y_tr_s, g_tr, lambdas, n_folds)
    model = _ridge_path(x_tr, y_tr_s, [lam])[0]
    err = _predict(model, x_te) - y_te_s  # (m, d) standardised
    planar = [i for i, d in enumerate(dims) if d in PLANAR_DIMS]
    boot = {"n_bootstrap": n_bootstrap, "seed": seed}

    def mse_of(cols, recentre=False):
        if not cols:
            return None
        e = err[:, cols]
        stat = (lambda idx: float(((e[idx] - e[idx].mean(axis=0)) ** 2).mean())) if recentre else (
            lambda idx: float((e[idx] ** 2).mean()))
        return group_bootstrap(stat, g_te, **boot).to_dict()

    mse = group_bootstrap(lambda idx: float((err[idx] ** 2).mean()), g_te, **boot)
    sq_mean = y_te_s**2  # predicting the probe-training mean (0 in standardised units)
    skill = group_bootstrap(lambda idx: float(1.0 - (err[idx] ** 2).mean() / max((sq_mean[idx]).mean(), 1e-12)),
                            g_te, **boot)
    sq_raw = ((err * y_std[dims]) ** 2).mean(axis=1)  # original units
    mse_raw = group_bootstrap(lambda idx: float(sq_raw[idx].mean()), g_te, **boot)
    return VOProbeResult(
        mse=mse,
        lam=lam,
        cv_mse=cv,
        cv_mse_mean=cv_mean,
        target_dims=dims,
        train=(train.name, [int(e) for e in train_eps]),
        test=(test.name, [int(e) for e in test_eps]),
        n_train_pairs=len(x_tr),
        extra={
            "gap": gap,
            "feature_dim": int(x_tr.shape[1]),
            "pair_mode": train.pair_mode,
            "heldout_skill": skill.to_dict(),
            "planar_dims": _dim_names(dims[i] for i in planar),
            "planar_mse": mse_of(planar),
            "mse_recentred": mse_of(list(range(len(dims))), recentre=True),
            "planar_mse_recentred": mse_of(planar, recentre=True),
            "mse_raw": mse_raw.to_dict(),  # unstandardised (metres / radians squared), for scale
            "mse_per_dim": dict(zip(_dim_names(dims), (float(v) for v in (err**2).mean(axis=0)))),
        },
    )


def probe_each(splits: dict[str, ProbeSplit], probe_train: str | None = None, *,
               test_fraction: float = DEFAULT_TEST_FRACTION, seed: int = 0,
               **fit_kw) -> dict[str, VOProbeResult | ProbeError]:
    """The held-out probe of every dataset in `splits`, {name: result, or the ProbeError that stopped it}.

    Without `probe_train` each dataset's probe is fit on its own training episodes and scored on its held-out
    ones; with it, the probe is fit on that dataset's training episodes and scored on every other dataset
    whole (and on its own held-out episodes). `fit_kw` go to fit_and_evaluate (gap, n_bootstrap, ...).
    """
    out: dict[str, VOProbeResult | ProbeError] = {}
    for name, split in splits.items():
        fit = split if probe_train is None else splits[probe_train]
        try:
            train, test = split_episodes(fit.episode_index, test_fraction, seed)
            out[name] = fit_and_evaluate(fit.select(train), split.select(test) if name == fit.name else split,
                                         seed=seed, **fit_kw)
        except ProbeError as err:
            out[name] = err
    return out


def heldout_skills(splits: dict[str, ProbeSplit], probe_train: str | None = None, *, gap: int = DEFAULT_GAP,
                   test_fraction: float = DEFAULT_TEST_FRACTION, n_bootstrap: int = 1000,
                   seed: int = 0) -> dict[str, dict]:
    """Held-out VO skill of one kind of feature on each dataset, {dataset: {"value", "ci"} or {"error"}}.

    `probe_each`'s splits (each dataset's own, or fit on `probe_train`'s training episodes), reduced to the
    held-out skill and its interval, with a dataset the probe cannot score kept as its error message.
    """
    out = {}
    for name, result in probe_each(splits, probe_train, test_fraction=test_fraction, seed=seed, gap=gap,
                                   n_bootstrap=n_bootstrap).items():
        if isinstance(result, ProbeError):
            out[name] = {"error": str(result)}
        else:
            skill = result.to_dict()["heldout_skill"]
            out[name] = {"value": skill["value"], "ci": [skill["ci_low"], skill["ci_high"]]}
    return out
