"""Visual-odometry linear probe on frozen embeddings (seed paper, Sec. 3 "frozen-embedding VO probe").

Definition (what results.json / report.md call "VO probe MSE"):
  - features  x_t = [z_t, z_{t+1}]  (2D,): frozen encoder embeddings (projector outputs) of dataset frames t
    and t+1 of the SAME episode (consecutive dataset frames, no frameskip);
  - target    y_t = delta_pose_t (6,): body-frame motion t -> t+1, standardised per dimension with the
    probe-training split's mean and std; dimensions that are constant on the training split (e.g. dz,
    droll, dpitch of a ground robot) carry no signal and are excluded (listed in the result);
  - model     closed-form ridge regression on features standardised with the training split's statistics,
    W = (X^T X + lambda I)^-1 X^T Y with an unpenalised intercept;
  - lambda    chosen on the probe-training split only, by episode-grouped K-fold cross-validation
    (whole episodes per fold; contiguous frame blocks when the split has a single episode);
  - skill     1 - CV MSE(chosen lambda) / CV MSE(predicting the training folds' mean), on the same folds:
    1 = motion decoded exactly, ~0 or below = no linear ego-motion signal in the embeddings (then the test
    MSE only measures how far held-out motion is from the training mean);
  - metric    mean squared error over held-out pairs and target dimensions (standardised units), with an
    episode-level bootstrap interval; also in the original units (`mse_raw`) and per dimension
    (`mse_per_dim`: a dimension nearly constant on the training split dominates the standardised MSE of
    another domain). Training and test episodes are disjoint: no frame of a training
    episode is ever in the test set.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_depth_wm.errors import DepthWMError
from lerobot_depth_wm.eval.stats import Estimate, group_bootstrap

DEFAULT_LAMBDAS = tuple(10.0**p for p in range(-3, 7))  # on standardised features (diag(X^T X) ~ n)
DEFAULT_TEST_FRACTION = 0.2
DEFAULT_CV_FOLDS = 5
# A target dimension whose std on the probe-training split is below this (0.1 mm or 0.1 mrad per frame: below
# any odometry's noise) is treated as constant and excluded: standardising by float32 round-off (e.g. the
# dpitch of a rigid camera on flat ground, ~1e-6) would multiply any other domain's error by 1e10.
CONSTANT_STD = 1e-4
DELTA_POSE_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")


class ProbeError(DepthWMError, ValueError):
    """The VO probe cannot be fit (too few episodes or pairs, mismatched inputs)."""


@dataclass
class ProbeSplit:
    """Frame-level inputs of one split, in dataset order (sorted by episode, then frame).

    Args:
        latents: (n, D) frozen embeddings of every frame.
        delta_pose: (n, 6) body-frame motion from each frame to the next.
        episode_index: (n,) episode of each frame.
        name: the dataset the split comes from (episodes of different datasets never coincide).
    """

    latents: np.ndarray
    delta_pose: np.ndarray
    episode_index: np.ndarray
    name: str = ""

    def select(self, episodes) -> "ProbeSplit":
        keep = np.isin(self.episode_index, np.asarray(list(episodes)))
        return ProbeSplit(self.latents[keep], self.delta_pose[keep], self.episode_index[keep], self.name)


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


def consecutive_pairs(episode_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (t, t+1) of consecutive frames that belong to the same episode."""
    episode_index = np.asarray(episode_index)
    t = np.flatnonzero(episode_index[:-1] == episode_index[1:])
    return t, t + 1


def pair_features(split: ProbeSplit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X (m, 2D), Y (m, 6), pair episode (m,)) for every within-episode pair of consecutive frames."""
    t, t1 = consecutive_pairs(split.episode_index)
    x = np.concatenate([split.latents[t], split.latents[t1]], axis=1).astype(np.float64)
    return x, split.delta_pose[t].astype(np.float64), split.episode_index[t]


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


def fit_and_evaluate(
    train: ProbeSplit,
    test: ProbeSplit,
    *,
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
    x_tr, y_tr, g_tr = pair_features(train)
    x_te, y_te, g_te = pair_features(test)
    if len(x_tr) < 4 or len(x_te) < 1:
        raise ProbeError(
            f"VO probe: {len(x_tr)} training pairs ({train.name!r}) and {len(x_te)} test pairs ({test.name!r}); "
            "need >= 4 and >= 1. Use longer or more episodes."
        )
    y_mean, y_std = y_tr.mean(axis=0), y_tr.std(axis=0)
    dims = [int(d) for d in np.flatnonzero(y_std >= CONSTANT_STD)]
    if not dims:
        raise ProbeError(f"VO probe: every delta_pose dimension is constant on {train.name!r}; nothing to regress.")
    y_tr_s = (y_tr[:, dims] - y_mean[dims]) / y_std[dims]
    y_te_s = (y_te[:, dims] - y_mean[dims]) / y_std[dims]
    lam, cv, cv_mean = select_lambda(x_tr, y_tr_s, g_tr, lambdas, n_folds)
    model = _ridge_path(x_tr, y_tr_s, [lam])[0]
    pred_s = _predict(model, x_te)  # (m, d) standardised
    sq = (pred_s - y_te_s) ** 2  # (m, d)
    sq_err = sq.mean(axis=1)  # (m,) per pair, averaged over dims
    mse = group_bootstrap(lambda idx: float(sq_err[idx].mean()), g_te, n_bootstrap=n_bootstrap, seed=seed)
    sq_raw = ((pred_s * y_std[dims] + y_mean[dims] - y_te[:, dims]) ** 2).mean(axis=1)  # original units
    mse_raw = group_bootstrap(lambda idx: float(sq_raw[idx].mean()), g_te, n_bootstrap=n_bootstrap, seed=seed)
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
            "mse_raw": mse_raw.to_dict(),  # unstandardised (metres / radians squared), for scale
            "mse_per_dim": {
                (DELTA_POSE_NAMES[d] if d < len(DELTA_POSE_NAMES) else f"dim{d}"): float(v)
                for d, v in zip(dims, sq.mean(axis=0))
            },
        },
    )
