"""Cross-domain latent geometry (seed paper, Fig. 3), computed in the full latent space.

Definitions (what results.json / report.md report) for domains A and B with embeddings (n_A, D), (n_B, D):
  - PCA per domain: U_A, U_B = top-k eigenvectors of each domain's own covariance;
  - subspace overlap(k)     = ||U_A[:, :k]^T U_B[:, :k]||_F^2 / k  in [0, 1] (1 = same subspace); when
    2k > D it cannot be below the dimensional floor (2k - D) / k, so only k <= D/2 is reported;
  - mean principal angle(k) = mean of arccos(singular values of U_A[:, :k]^T U_B[:, :k]), in degrees;
  - centroid separation     = ||mu_A - mu_B|| / sigma_pooled with sigma_pooled^2 the per-dimension pooled
    variance averaged over the D dimensions (the RMS within-domain spread along one axis);
  - silhouette              = mean over points of (b - a) / max(a, b), a = mean Euclidean distance to the
    point's own domain, b = to the other domain (0: indistinguishable, 1: far apart, tight clusters);
  - kNN / linear accuracy   = domain classification accuracy on held-out episodes (k nearest neighbours on
    standardised features; L2-regularised logistic regression), balanced by weighting both domains equally.
Point sets are subsampled (seeded) to `max_points` per domain for the quadratic-cost metrics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class GeometrySettings:
    """Args:
    max_points: per-domain subsample for silhouette and the classifiers.
    knn_k: neighbours of the kNN classifier.
    test_fraction: fraction of each domain's episodes held out for the classifiers.
    linear_l2: L2 weight of the logistic regression (on standardised features).
    seed: for subsampling and splits.
    """

    max_points: int = 2000
    knn_k: int = 5
    test_fraction: float = 0.3
    linear_l2: float = 1e-3
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def pca_basis(x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Top-k principal directions (D, k) and their variances (k,) of x (n, D), largest first."""
    xc = x - x.mean(axis=0)
    evals, evecs = np.linalg.eigh(xc.T @ xc / max(len(x) - 1, 1))
    order = np.argsort(evals)[::-1][:k]
    return evecs[:, order], evals[order]


def subspace_curves(a: np.ndarray, b: np.ndarray, k_max: int | None = None) -> dict[str, list[float]]:
    """Overlap, mean principal angle (deg) and the overlap floor for k = 1..k_max (default D // 2)."""
    d = a.shape[1]
    k_max = k_max or max(d // 2, 1)
    ua, _ = pca_basis(a, k_max)
    ub, _ = pca_basis(b, k_max)
    overlap, angle, floor = [], [], []
    for k in range(1, k_max + 1):
        m = ua[:, :k].T @ ub[:, :k]  # (k, k)
        sv = np.clip(np.linalg.svd(m, compute_uv=False), 0.0, 1.0)
        overlap.append(float((sv**2).sum() / k))
        angle.append(float(np.degrees(np.arccos(sv)).mean()))
        floor.append(max(0.0, (2 * k - d) / k))
    return {"k": list(range(1, k_max + 1)), "overlap": overlap, "mean_angle_deg": angle, "overlap_floor": floor}


def centroid_separation(a: np.ndarray, b: np.ndarray) -> float:
    """||mu_A - mu_B|| in units of the pooled per-dimension standard deviation."""
    pooled_var = ((len(a) - 1) * a.var(axis=0, ddof=1) + (len(b) - 1) * b.var(axis=0, ddof=1)) / (len(a) + len(b) - 2)
    return float(np.linalg.norm(a.mean(axis=0) - b.mean(axis=0)) / np.sqrt(max(pooled_var.mean(), 1e-24)))


def _distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    sq = (x**2).sum(1)[:, None] + (y**2).sum(1)[None, :] - 2.0 * x @ y.T
    return np.sqrt(np.maximum(sq, 0.0))


def silhouette(a: np.ndarray, b: np.ndarray) -> float:
    """Mean silhouette coefficient of the two-cluster labelling (A, B), Euclidean distance."""
    x = np.concatenate([a, b]).astype(np.float64)
    labels = np.concatenate([np.zeros(len(a), bool), np.ones(len(b), bool)])
    dist = _distances(x, x)
    scores = np.empty(len(x))
    for own in (False, True):
        rows = labels == own
        same = dist[np.ix_(rows, rows)].sum(1) / max(rows.sum() - 1, 1)  # excludes the zero self-distance
        other = dist[np.ix_(rows, ~rows)].mean(1)
        scores[rows] = (other - same) / np.maximum(np.maximum(same, other), 1e-12)
    return float(scores.mean())


def _balanced_accuracy(pred: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean([np.mean(pred[y == c] == c) for c in (0, 1)]))


def knn_accuracy(x_tr, y_tr, x_te, y_te, k: int = 5) -> float:
    """Balanced held-out accuracy of a k-nearest-neighbour vote (standardised with training statistics)."""
    mean, std = x_tr.mean(0), x_tr.std(0) + 1e-8
    d = _distances((x_te - mean) / std, (x_tr - mean) / std)
    nn = np.argsort(d, axis=1)[:, :k]
    pred = (y_tr[nn].mean(axis=1) > 0.5).astype(int)
    return _balanced_accuracy(pred, y_te)


def linear_accuracy(x_tr, y_tr, x_te, y_te, l2: float = 1e-3, steps: int = 100) -> float:
    """Balanced held-out accuracy of class-balanced L2 logistic regression (L-BFGS, standardised features)."""
    mean, std = x_tr.mean(0), x_tr.std(0) + 1e-8
    xt = torch.as_tensor((x_tr - mean) / std, dtype=torch.float64)
    yt = torch.as_tensor(y_tr, dtype=torch.float64)
    weight = torch.where(yt > 0.5, 0.5 / yt.mean(), 0.5 / (1 - yt.mean()))
    w = torch.zeros(xt.shape[1], dtype=torch.float64, requires_grad=True)
    bias = torch.zeros((), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w, bias], max_iter=steps, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = (weight * torch.nn.functional.binary_cross_entropy_with_logits(xt @ w + bias, yt, reduction="none")).mean()
        loss = loss + l2 * (w**2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        logits = torch.as_tensor((x_te - mean) / std, dtype=torch.float64) @ w + bias
    return _balanced_accuracy((logits > 0).numpy().astype(int), y_te)


def _holdout(episodes: np.ndarray, test_fraction: float, rng) -> np.ndarray:
    """Boolean test mask: whole episodes when there are >= 2, else the last part of the single episode."""
    labels = np.unique(episodes)
    if len(labels) >= 2:
        n_test = min(len(labels) - 1, max(1, int(round(test_fraction * len(labels)))))
        return np.isin(episodes, rng.permutation(labels)[:n_test])
    mask = np.zeros(len(episodes), bool)
    mask[int(len(episodes) * (1 - test_fraction)) :] = True
    return mask


def _subsample(x: np.ndarray, groups: np.ndarray, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    if len(x) <= n:
        return x, groups
    keep = np.sort(rng.choice(len(x), size=n, replace=False))
    return x[keep], groups[keep]


def geometry_metrics(a, episodes_a, b, episodes_b, settings: GeometrySettings = GeometrySettings()) -> dict:
    """Every cross-domain metric for one model and one pair of domains (JSON-ready)."""
    rng = np.random.default_rng(settings.seed)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    out = {
        "n_a": len(a), "n_b": len(b), "dim": a.shape[1],
        "subspace": subspace_curves(a, b),
        "centroid_separation_sigma": centroid_separation(a, b),
    }
    sa, ea = _subsample(a, np.asarray(episodes_a), settings.max_points, rng)
    sb, eb = _subsample(b, np.asarray(episodes_b), settings.max_points, rng)
    out["silhouette"] = silhouette(sa, sb)
    test_a, test_b = _holdout(ea, settings.test_fraction, rng), _holdout(eb, settings.test_fraction, rng)
    x_tr = np.concatenate([sa[~test_a], sb[~test_b]])
    y_tr = np.concatenate([np.zeros((~test_a).sum(), int), np.ones((~test_b).sum(), int)])
    x_te = np.concatenate([sa[test_a], sb[test_b]])
    y_te = np.concatenate([np.zeros(test_a.sum(), int), np.ones(test_b.sum(), int)])
    out["knn_accuracy"] = knn_accuracy(x_tr, y_tr, x_te, y_te, settings.knn_k)
    out["linear_accuracy"] = linear_accuracy(x_tr, y_tr, x_te, y_te, settings.linear_l2)
    out["n_classifier_test"] = int(len(y_te))
    # summaries over k = 1..D/2 (the informative band; see the module docstring)
    out["mean_overlap"] = float(np.mean(out["subspace"]["overlap"]))
    out["mean_principal_angle_deg"] = float(np.mean(out["subspace"]["mean_angle_deg"]))
    return out


def pca_2d(a: np.ndarray, b: np.ndarray, max_points: int = 1500, seed: int = 0) -> dict:
    """2-D projection of both domains on the pooled top-2 principal directions (for the scatter plot)."""
    rng = np.random.default_rng(seed)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    pooled = np.concatenate([a, b])
    basis, var = pca_basis(pooled, 2)
    mean = pooled.mean(0)
    pa, pb = (a - mean) @ basis, (b - mean) @ basis
    total = np.trace(np.cov(pooled.T)) if pooled.shape[1] > 1 else float(pooled.var())
    sub = lambda p: p[np.sort(rng.choice(len(p), size=min(len(p), max_points), replace=False))]  # noqa: E731
    return {
        "a": sub(pa), "b": sub(pb),
        "mean_a": pa.mean(0), "mean_b": pb.mean(0), "cov_a": np.cov(pa.T), "cov_b": np.cov(pb.T),
        "explained": (var / max(total, 1e-24)).tolist(),
    }
