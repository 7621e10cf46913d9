"""How a set of latents Z (n, D) spreads: the one definition used by the training log and the eval report.

  - effective rank   exp(H(p)), p = the eigenvalues of Z's covariance divided by their sum (the squared
                     singular values of the centred Z), H the Shannon entropy (Roy & Vetterli 2007): D for an
                     isotropic cloud, 1 when one direction holds all the variance, 0 for a single point;
  - between-episode share  sum_e n_e |mean_e - mean|^2 / sum_i |z_i - mean|^2: the fraction of the total
                     variance explained by which episode a frame comes from; ego-motion lives in the rest.

Computed in float64 whatever the input dtype, so the log of a bf16 run and the report agree.
"""

from __future__ import annotations

import torch
from torch import Tensor


def effective_rank(z: Tensor) -> float:
    """exp(entropy) of the normalised covariance spectrum of z (n, D); 0.0 when z has no variance."""
    z = torch.as_tensor(z).detach().to(torch.float64)
    eig = torch.linalg.svdvals(z - z.mean(0, keepdim=True)).square()  # (min(n, D),) covariance eigenvalues x (n-1)
    total = eig.sum()
    if not total > 0:
        return 0.0
    p = eig / total
    p = p[p > 0]
    return float(torch.exp(-(p * p.log()).sum()))


def between_episode_share(z: Tensor, episodes: Tensor) -> float:
    """Share (0..1) of the total variance of z (n, D) explained by the means of its episodes (n,)."""
    z = torch.as_tensor(z).detach().to(torch.float64)
    episodes = torch.as_tensor(episodes).reshape(-1)
    centred = z - z.mean(0, keepdim=True)  # (n, D)
    total = centred.square().sum()
    if not total > 0:
        return 0.0
    groups, inverse, counts = torch.unique(episodes, return_inverse=True, return_counts=True)
    sums = centred.new_zeros(len(groups), z.shape[1]).index_add_(0, inverse.to(centred.device), centred)  # (G, D)
    between = (sums.square().sum(1) / counts.to(sums)).sum()  # sum_e n_e |mean_e|^2
    return float(between / total)
