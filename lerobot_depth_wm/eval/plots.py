"""PNG figures of the evaluation (seed paper, Fig. 3 and the surprise / rollout protocols).

Each function draws one figure from the numbers the metrics produced and returns the file it wrote.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

DPI = 110


def _colors(n: int) -> list:
    return [plt.get_cmap("tab10")(i % 10) for i in range(n)]


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_subspace(per_model: dict[str, dict], pair: str, path: Path) -> Path:
    """Principal-subspace overlap and mean principal angle vs k (one line per model), with the floor."""
    fig, (ax_o, ax_a) = plt.subplots(1, 2, figsize=(11, 4))
    for ax in (ax_o, ax_a):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for color, (model, g) in zip(_colors(len(per_model)), per_model.items()):
        s = g["subspace"]
        ax_o.plot(s["k"], s["overlap"], color=color, label=model)
        ax_a.plot(s["k"], s["mean_angle_deg"], color=color, label=model)
    # k <= D/2 only: above it the overlap is forced up by the dimensional floor (2k - D) / k
    ax_o.set(xlabel="k (top principal directions per domain)", ylabel="subspace overlap ||U_A^T U_B||²_F / k",
             ylim=(0, 1.02), title=f"Subspace overlap — {pair}")
    ax_a.set(xlabel="k", ylabel="mean principal angle (deg)", ylim=(0, 90), title=f"Mean principal angle — {pair}")
    for ax in (ax_o, ax_a):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def _ellipse(ax, mean, cov, color, n_sigma: float = 2.0):
    evals, evecs = np.linalg.eigh(np.atleast_2d(cov))
    evals = np.maximum(evals, 0)
    angle = np.degrees(np.arctan2(evecs[1, -1], evecs[0, -1]))
    width, height = 2 * n_sigma * np.sqrt(evals[-1]), 2 * n_sigma * np.sqrt(evals[0])
    ax.add_patch(Ellipse(mean, width, height, angle=angle, fill=False, color=color, lw=2))


def plot_pca(per_model: dict[str, dict], metrics: dict[str, dict], names: tuple[str, str], path: Path) -> Path:
    """2-D pooled PCA of both domains per model, 2σ ellipses, full-space metrics annotated."""
    n = len(per_model)
    fig, axes = plt.subplots(1, n, figsize=(5 * n, 4.6), squeeze=False)
    colors = ("tab:blue", "tab:orange")
    for ax, (model, p) in zip(axes[0], per_model.items()):
        for pts, mean, cov, color, label in ((p["a"], p["mean_a"], p["cov_a"], colors[0], names[0]),
                                             (p["b"], p["mean_b"], p["cov_b"], colors[1], names[1])):
            ax.scatter(pts[:, 0], pts[:, 1], s=4, alpha=0.35, color=color, label=label)
            _ellipse(ax, mean, cov, color)
        g = metrics[model]
        text = (f"full {g['dim']}-D space:\ncentroid sep. {g['centroid_separation_sigma']:.2f}σ\n"
                f"silhouette {g['silhouette']:.3f}\nkNN acc. {g['knn_accuracy']:.3f}\n"
                f"linear acc. {g['linear_accuracy']:.3f}\nmean overlap {g['mean_overlap']:.3f}")
        ax.text(0.02, 0.98, text, transform=ax.transAxes, va="top", fontsize=8,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"})
        ev = p["explained"]
        ax.set(title=model, xlabel=f"PC1 ({ev[0]:.0%} var.)", ylabel=f"PC2 ({ev[1]:.0%} var.)" if len(ev) > 1 else "PC2")
        ax.legend(loc="lower right", fontsize=8, markerscale=3)
        ax.autoscale_view()
    fig.suptitle(f"2-D PCA of {names[0]} vs {names[1]} (2σ ellipses; metrics computed in the full space)")
    return _save(fig, path)


def plot_rollout(per_model: dict[str, dict], datasets: list[str], path: Path) -> Path:
    """Goal (cos at step k) and trajectory (mean cos over 1..k) similarity vs horizon, per dataset."""
    fig, axes = plt.subplots(1, len(datasets), figsize=(5.5 * len(datasets), 4), squeeze=False)
    for ax, d in zip(axes[0], datasets):
        for color, (model, per_ds) in zip(_colors(len(per_model)), per_model.items()):
            res = per_ds.get(d, {})
            valid = [(int(k[1:]), v) for k, v in res.items() if "curve" in v]
            if not valid:
                continue
            h_max, longest = max(valid, key=lambda kv: kv[0])
            steps = np.arange(1, h_max + 1)
            curve = np.asarray(longest["curve"])
            ax.plot(steps, curve, color=color, label=f"{model} goal")
            ax.plot(steps, np.cumsum(curve) / steps, color=color, ls="--", label=f"{model} trajectory")
            for h, v in valid:
                for key, marker in (("goal", "o"), ("trajectory", "s")):
                    e = v[key]
                    ax.errorbar([h], [e["value"]], yerr=[[e["value"] - e["ci_low"]], [e["ci_high"] - e["value"]]],
                                color=color, marker=marker, capsize=3, ls="none")
        ax.set(xlabel="horizon h (model steps)", ylabel="cosine similarity", title=f"Rollout fidelity — {d}")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_surprise(per_model: dict[str, object], dataset: str, path: Path) -> Path:
    """Histograms of plausible vs perturbed surprise: rows = models, columns = perturbation types."""
    models = list(per_model)
    types = list(next(iter(per_model.values())).perturbed)
    fig, axes = plt.subplots(len(models), len(types), figsize=(3.6 * len(types), 2.8 * len(models)), squeeze=False)
    for i, m in enumerate(models):
        s = per_model[m]
        for j, t in enumerate(types):
            ax = axes[i, j]
            both = np.concatenate([s.plausible, s.perturbed[t]])
            both = both[np.isfinite(both)]
            if len(both) == 0:
                continue
            bins = np.linspace(both.min(), both.max() + 1e-12, 40)
            ax.hist(s.plausible, bins=bins, alpha=0.55, color="tab:green", label="plausible", density=True)
            ax.hist(s.perturbed[t], bins=bins, alpha=0.55, color="tab:red", label=t, density=True)
            sep = s.perturbed[t].mean() - s.plausible.mean()
            acc = (s.perturbed[t] > s.plausible).mean()
            ax.set_title(f"{m}: {t}\nsep {sep:.3g}, acc {acc:.2f}", fontsize=9)
            ax.set_xlabel("surprise (latent MSE)", fontsize=8)
            ax.set_ylabel("density", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.legend(fontsize=7)
    fig.suptitle(f"Surprise distributions — {dataset}")
    fig.tight_layout()
    return _save(fig, path)
