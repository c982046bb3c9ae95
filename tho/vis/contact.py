"""The interaction heatmap: SCAT's HI cross-attention shown on the human mesh (paper Fig. 5).

Human-Guided Contact Injection (Sec. 3.3) lets each object token (query) attend to the ``N_h``
human tokens (keys), which sit on ``N_h`` vertices of the body mesh. Following the paper, the
heat of a human token is the attention weight it receives averaged over all object queries;
it is spread from the token vertices to every vertex of the mesh by Gaussian weights over the
nearest tokens on the rest template (so that neighbouring tokens blend smoothly) and shown with
a colour map, min-max normalised per frame.
"""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree

COLORMAP = "turbo"


def token_contact(hi_attention: np.ndarray) -> np.ndarray:
    """HI weights ``[..., N_o, N_h]`` -> heat per human token ``[..., N_h]`` (mean over queries)."""
    return np.asarray(hi_attention, dtype=np.float32).mean(axis=-2)


def spread_matrix(template: np.ndarray, token_indices: np.ndarray, k: int = 4) -> scipy.sparse.csr_matrix:
    """``[V, N_h]`` row-stochastic weights from the tokens to every vertex of ``template [V, 3]``.

    Each vertex takes its ``k`` nearest token vertices, weighted by a Gaussian whose width is
    the median spacing between neighbouring tokens.
    """
    template = np.asarray(template, dtype=np.float64)
    tokens = template[np.asarray(token_indices)]
    k = min(k, len(tokens))
    tree = cKDTree(tokens)
    spacing = np.median(tree.query(tokens, k=2)[0][:, 1]) if len(tokens) > 1 else 1.0
    dist, nearest = tree.query(template, k=k)
    dist, nearest = dist.reshape(len(template), k), nearest.reshape(len(template), k)
    w = np.exp(-0.5 * (dist / max(spacing, 1e-9)) ** 2)
    w /= w.sum(axis=1, keepdims=True)
    rows = np.repeat(np.arange(len(template)), k)
    return scipy.sparse.csr_matrix((w.reshape(-1), (rows, nearest.reshape(-1))), shape=(len(template), len(tokens)))


def vertex_heat(contact: np.ndarray, spread: scipy.sparse.csr_matrix) -> np.ndarray:
    """Token heat ``[T, N_h]`` -> vertex heat ``[T, V]`` in [0, 1], min-max normalised per frame
    (a frame whose attention is uniform is all 0)."""
    heat = np.asarray(spread @ np.asarray(contact, dtype=np.float64).T).T  # [T, V]
    low = heat.min(axis=1, keepdims=True)
    span = heat.max(axis=1, keepdims=True) - low
    return np.where(span > 1e-12, (heat - low) / np.where(span > 1e-12, span, 1.0), 0.0).astype(np.float32)


def heat_colors(heat: np.ndarray, cmap: str = COLORMAP) -> np.ndarray:
    """Heat in [0, 1] ``[...]`` -> RGB ``[..., 3]`` in [0, 1] through a matplotlib colour map."""
    import matplotlib

    return matplotlib.colormaps[cmap](np.clip(heat, 0.0, 1.0))[..., :3].astype(np.float32)


def contact_figure(tiles: Sequence[np.ndarray], titles: Sequence[str], cmap: str = COLORMAP) -> bytes:
    """The heatmap tiles (uint8 RGB images) side by side with a colour bar -> PNG bytes."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    if not tiles:
        raise ValueError("contact_figure needs at least one tile")
    height = 3.0
    widths = [t.shape[1] / t.shape[0] * height for t in tiles]
    fig = Figure(figsize=(sum(widths) + 1.2, height + 0.5), layout="constrained")
    axes = fig.subplots(1, len(tiles), width_ratios=widths, squeeze=False)[0]
    for ax, tile, title in zip(axes, tiles, titles):
        ax.imshow(tile)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    bar = fig.colorbar(ScalarMappable(Normalize(0, 1), cmap), ax=list(axes), shrink=0.8)
    bar.set_label("HI attention, mean over object queries (per-frame min-max)", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    return buf.getvalue()
