"""Stage 4: the normalized Cheeger cut by a sweep over a face ordering.

For an ordering of the nodes by a weight ``y`` (the spectral embedding), the
sweep (Szlam & Bresson 2010) scores every threshold set ``S_t`` = the ``t``
nodes with the smallest ``y`` by the normalized Cheeger ratio::

    h(S) = cut(S, S^c) / min(vol S, vol S^c)

and keeps the minimum. ``vol`` is the weighted degree by default (the
paper's), or any non-negative per-node volume (e.g. face area). An edge
``(i, j)`` is cut exactly for the thresholds between the positions of ``i``
and ``j`` in the ordering, so all ``n - 1`` cut values come from one
difference array and a cumulative sum: O(m + n log n) in all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats, SparseMatrix

__all__ = ["SweepCut", "SweepGraph", "sweep_graph", "cheeger_sweep", "cheeger_ratio", "cut_weight",
           "node_volume"]


@dataclass(frozen=True, repr=False)
class SweepCut(ShortRepr):
    """Best threshold cut of a sweep.

    Attributes
    ----------
    mask : (n,) bool array, True on ``S`` (the side with the smaller ``y``).
    ratio : float, ``cut / min(vol S, vol S^c)``.
    cut : float, total weight of the edges between ``S`` and ``S^c``.
    volume : (float, float), ``vol S`` and ``vol S^c``.
    threshold : float, ``y`` of the last node in ``S``.
    """

    mask: np.ndarray
    ratio: float
    cut: float
    volume: tuple
    threshold: float


@dataclass(frozen=True, repr=False)
class SweepGraph(ShortRepr):
    """A graph as the sweep reads it: each undirected edge once, and node volumes.

    Built once per part by :func:`sweep_graph`; a part is swept along many
    orderings (every embedding column and direction), and extracting the
    upper triangle of the matrix again for each was most of the sweep's time.

    Attributes
    ----------
    row, col : (m,) int arrays, the ends of each edge (row < col).
    weight : (m,) float array, the edge weights.
    volume : (n,) float array, the node volumes.
    """

    row: np.ndarray
    col: np.ndarray
    weight: np.ndarray
    volume: np.ndarray


def sweep_graph(adjacency: SparseMatrix, volume: ArrayLike | None = None) -> SweepGraph:
    """The edges (each once) and node volumes of ``adjacency``, for repeated sweeps.

    Parameters
    ----------
    adjacency : (n, n) sparse symmetric similarity matrix.
    volume : (n,) float array, optional; the weighted degree when omitted.

    Returns
    -------
    SweepGraph
    """
    a = sp.csr_matrix(adjacency)
    if not a.has_canonical_format:  # sorted, each entry once (as sp.triu gives); not in place
        a = a.copy()
        a.sum_duplicates()
    coo = a.tocoo()  # row-major, as the CSR arrays are
    upper = coo.col > coo.row
    return SweepGraph(row=coo.row[upper], col=coo.col[upper], weight=coo.data[upper],
                      volume=node_volume(a, volume))


def node_volume(adjacency: SparseMatrix, volume: ArrayLike | None = None) -> Floats:
    """Per-node volume: the weighted degree, or the given array, shape (n,)."""
    if volume is None:
        return np.asarray(sp.csr_matrix(adjacency).sum(axis=1), np.float64).ravel()
    vol = np.asarray(volume, np.float64)
    if vol.shape != (adjacency.shape[0],):
        raise ValueError(f"volume has shape {vol.shape}, expected ({adjacency.shape[0]},)")
    return vol


def cut_weight(adjacency: SparseMatrix, mask: ArrayLike) -> float:
    """Total weight of the edges between ``mask`` and its complement."""
    a = sp.coo_matrix(adjacency)
    mask = np.asarray(mask, bool)
    # Each undirected edge appears twice in a symmetric matrix; count it once.
    return float(a.data[mask[a.row] & ~mask[a.col]].sum())


def cheeger_ratio(adjacency: SparseMatrix, mask: ArrayLike, volume: ArrayLike | None = None,
                  balance: float = 1.0) -> float:
    """Normalized Cheeger ratio of one node set.

    Parameters
    ----------
    adjacency : (n, n) sparse symmetric similarity matrix.
    mask : (n,) bool array, the set ``S``.
    volume : (n,) float array, optional (weighted degree by default).
    balance : float, see :func:`cheeger_sweep`.

    Returns
    -------
    float; ``inf`` when one side is empty.
    """
    mask = np.asarray(mask, bool)
    vol = node_volume(adjacency, volume)
    cut = cut_weight(adjacency, mask)
    small = min(vol[mask].sum(), vol[~mask].sum())
    if balance != 1.0:
        small = small ** balance * vol.sum() ** (1.0 - balance)
    return float(cut / small) if small > 0 else float("inf")


def cheeger_sweep(adjacency: SparseMatrix, y: ArrayLike, volume: ArrayLike | None = None,
                  min_side: int = 1, balance: float = 1.0, size: ArrayLike | None = None,
                  min_size: float = 0.0) -> SweepCut:
    """Minimise the normalized Cheeger ratio over the threshold sets of ``y``.

    Parameters
    ----------
    adjacency : (n, n) sparse symmetric similarity matrix, n >= 2, or the
        :class:`SweepGraph` of one (then ``volume`` is the graph's own).
    y : (n,) float array, node ordering weight.
    volume : (n,) float array, optional; weighted degree when omitted.
    min_side : int, smallest number of nodes allowed on either side.
    balance : float in (0, 1]
        Exponent ``p`` of the generalised ratio
        ``cut / (min(vol S, vol S^c)**p * vol(V)**(1 - p))``; 1 is the
        normalized Cheeger ratio, smaller values penalise small sides less
        (so small appendages with cheap boundaries can be cut off).
    size : (n,) float array, optional, what each node weighs for ``min_size``
        (faces per aggregate, or area).
    min_size : float, smallest total ``size`` allowed on either side (with
        ``size``; on top of ``min_side``).

    Returns
    -------
    SweepCut
    """
    y = np.asarray(y, np.float64)
    n = y.shape[0]
    if n < 2:
        raise ValueError(f"cannot cut a graph of {n} node(s)")
    if isinstance(adjacency, SweepGraph):
        if volume is not None:
            raise ValueError("a SweepGraph has its volumes already: pass them to sweep_graph")
        graph = adjacency
    else:
        graph = sweep_graph(adjacency, volume)
    vol = graph.volume
    if vol.shape != (n,):
        raise ValueError(f"the graph has {vol.shape[0]} nodes, y has {n}")
    order = np.argsort(y, kind="stable")
    pos = np.empty(n, np.int64)
    pos[order] = np.arange(n)
    pi, pj = pos[graph.row], pos[graph.col]
    lo = np.minimum(pi, pj)
    hi = np.maximum(pi, pj)
    # Edge (i, j) is cut for S_t with lo < t <= hi (t = |S_t|).
    diff = np.bincount(lo + 1, weights=graph.weight, minlength=n + 1)
    diff -= np.bincount(hi + 1, weights=graph.weight, minlength=n + 1)
    cut = np.cumsum(diff)[1:n]
    vol_s = np.cumsum(vol[order])[: n - 1]
    total = vol.sum()
    small = np.minimum(vol_s, total - vol_s)
    if balance != 1.0:
        small = np.maximum(small, 0.0) ** balance * total ** (1.0 - balance)
    positive = small > 0
    ratio = cut / np.where(positive, small, 1.0)  # (no errstate: it costs more than the sweep)
    ratio[~positive] = np.inf
    m = max(1, int(min_side))
    if 2 * m > n:
        m = 1
    # Thresholds t = 1 .. n-1 at index t-1; sides below m nodes are not allowed.
    ratio[: m - 1] = np.inf
    ratio[n - m:] = np.inf
    if size is not None and min_size > 0:
        weigh = np.asarray(size, np.float64)
        size_s = np.cumsum(weigh[order])[: n - 1]
        small_size = np.minimum(size_s, weigh.sum() - size_s)
        if np.any(small_size >= min_size):  # else: the node-count rule alone
            ratio[small_size < min_size] = np.inf
    best = int(np.argmin(ratio))
    t = best + 1
    mask = np.zeros(n, bool)
    mask[order[:t]] = True
    return SweepCut(mask=mask, ratio=float(ratio[best]), cut=float(cut[best]),
                    volume=(float(vol_s[best]), float(total - vol_s[best])),
                    threshold=float(y[order[t - 1]]))
