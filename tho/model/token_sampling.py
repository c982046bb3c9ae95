"""Which surface points become tokens: deterministic farthest-point sampling (FPS).

The paper does not state the token counts; THO follows its closest relatives (CONTHO, HOI-TG):
``N_h = 431`` human-vertex tokens, chosen once from the neutral body template by FPS starting at
vertex 0, and ``N_o`` object-token points chosen by FPS on each centred object template (done on
the data side with the same function). FPS spreads the tokens evenly over the surface, and
starting from a fixed vertex with first-index tie-breaking makes the choice reproducible: the
same template always gives the same indices.
"""

from __future__ import annotations

import torch


def farthest_point_sampling(points: torch.Tensor, k: int, start: int = 0) -> torch.Tensor:
    """Indices ``[k]`` of ``points [N, 3]``: start at ``start``, then repeatedly the point farthest
    (Euclidean) from those chosen; ties go to the lowest index. Computed in float64 on the
    points' device, so the result does not depend on the input precision.
    """
    if points.ndim != 2 or points.shape[-1] != 3:
        raise ValueError(f"farthest_point_sampling expects points [N, 3], got {tuple(points.shape)}")
    n = points.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"cannot choose {k} of {n} points by farthest-point sampling")
    if not 0 <= start < n:
        raise ValueError(f"start index {start} is outside the {n} points")
    p = points.detach().to(torch.float64)
    chosen = torch.empty(k, dtype=torch.long, device=points.device)
    chosen[0] = start
    dist = (p - p[start]).square().sum(-1)
    for i in range(1, k):
        nxt = torch.argmax(dist)
        chosen[i] = nxt
        dist = torch.minimum(dist, (p - p[nxt]).square().sum(-1))
    return chosen


def human_token_indices(template: torch.Tensor, n_tokens: int = 431) -> torch.Tensor:
    """The ``N_h`` human-token vertex indices ``[n_tokens]`` of a body template ``[V, 3]``."""
    return farthest_point_sampling(template, n_tokens, start=0)
