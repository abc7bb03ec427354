"""Stage 5b: the best 2-way cut of one connected part.

The spectral embedding swept column by column (:mod:`.cheeger`), the sides
made connected (every piece of a side but its largest moves to the other),
and forced cuts when a count asks for more parts than there are natural
boundaries.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .cheeger import cheeger_ratio, cheeger_sweep, cut_weight, sweep_graph
from .spectral import fiedler_vector, normalize_rows, spectral_embedding
from .reprs import ShortRepr

__all__ = ["Candidate", "CutRule", "best_cut", "significance_of"]


@dataclass(repr=False)
class Candidate(ShortRepr):
    """The cut a leaf would get if it were split next.

    Attributes
    ----------
    mask : (n_leaf_nodes,) bool array (one side), or None when the leaf cannot be split.
    ratio : float, generalised Cheeger ratio of the cut (0 for a component split).
    score : float, the stopping statistic ``ratio * sqrt(leaf size)``.
    cut : float, weight of the cut edges.
    kind : "cut", "forced", "component" or "none".
    fallback : a cut rejected for its too small side, used only when nothing
        else can be split and a count must be reached.
    length, crease : see :class:`Split`.
    """

    mask: np.ndarray | None
    ratio: float
    score: float
    cut: float
    kind: str
    fallback: np.ndarray | None = None
    length: float = float("nan")
    crease: float = float("nan")


NO_CUT = Candidate(None, np.inf, np.inf, 0.0, "none")


def significance_of(score, crease, share, exponents):
    """How clearly a cut marks a part (lower: clearer), the automatic mode's statistic
    with ``significance``: ``score * crease**c * share**(-s)``.

    Parameters
    ----------
    score : float, the cut's ``ratio * sqrt(size)`` (:class:`~.hierarchy.Split`).
    crease : float, the mean similarity factor along the cut (1 through smooth surface,
        near 0 along a concave crease or a saddle); NaN (no lengths) reads as 1.
    share : float in (0, 1], the smaller side's share of the whole surface's area.
    exponents : (c, s), floats >= 0.

    Returns
    -------
    float >= 0.

    A thin part is cheap to cut anywhere (a cylinder of radius r and length H cut
    across its middle scores about ``2 sqrt(2 pi r / H)``), so by the score alone a
    table's leg cut again looks like a part; a person's boundary follows a crease
    (``crease**c`` lowers the value along one) and a small piece is a part less often
    than a large one (``share**-s`` raises it for a small side).
    """
    c, s = exponents
    crease = 1.0 if not np.isfinite(crease) else max(float(crease), 0.0)
    return float(score) * crease ** c * max(float(share), 1e-12) ** (-s)


@dataclass
class CutRule:
    """How one leaf is cut: the spectral sweep and the limits on its sides.

    Attributes are the parameters of :func:`best_cut` plus ``min_size`` (the
    smallest side, in the unit of the node sizes: faces, or area fractions)
    and ``forced_score``/``forced_balance`` (only with a target count; see
    :func:`recursive_bisection`).
    """

    n_vectors: int = 2
    solver: str = "auto"
    seed: int = 0
    multi_sweep: bool = False
    normalize: bool = True
    balance: float = 1.0
    min_size: float = 1
    forced_score: float = np.inf
    forced_balance: float | None = None
    near_tie: float = 0.0
    directions: int = 0
    significance: tuple | None = None

    def candidate(self, sub, area, volume, size, mass, timer, lengths=None, total_area=None):
        """The candidate cut of one connected leaf.

        Parameters
        ----------
        sub : (n, n) csr_matrix, the leaf's subgraph (connected).
        area, size : (n,) arrays of the leaf's nodes (size: faces or area fraction).
        volume, mass : (n,) arrays or None (weighted degree).
        timer : list [wall, cpu] the eigensolve time is added to.
        lengths : (n, n) csr_matrix or None, the links' plain lengths, and total_area :
            float, the whole surface's: with ``significance`` the columns' cuts are
            ranked by :func:`significance_of` instead of their ratio.
        """
        leaf_size = float(size.sum())
        if leaf_size < 2 * self.min_size:
            return NO_CUT
        min_side = max(1, int(np.ceil(self.min_size * area.size / leaf_size)))
        leaf_area = float(area.sum())
        whole = leaf_area if total_area is None else float(total_area)

        def by_significance(sweep):
            length = cut_weight(lengths, sweep.mask)
            side = float(area[sweep.mask].sum())
            return significance_of(sweep.ratio, sweep.cut / length if length > 0 else 0.0,
                                   min(side, leaf_area - side) / whole, self.significance)

        rank = by_significance if self.significance is not None and lengths is not None \
            else None
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        mask, ratio, cut, _, forced = best_cut(
            sub, n_vectors=self.n_vectors, solver=self.solver, seed=self.seed, volume=volume,
            area=area, min_side=min_side, multi_sweep=self.multi_sweep,
            normalize=self.normalize, balance=self.balance,
            forced_ratio=self.forced_score / np.sqrt(leaf_size),
            forced_balance=self.forced_balance, mass=mass, near_tie=self.near_tie,
            directions=self.directions, size=size,
            min_size=self.min_size, rank=rank)
        timer[0] += time.perf_counter() - t_wall
        timer[1] += time.process_time() - t_cpu
        small = min(size[mask].sum(), size[~mask].sum())
        fallback = None
        if small < self.min_size:
            fallback, mask = mask, None
        return Candidate(mask, ratio, ratio * np.sqrt(leaf_size), cut,
                         "forced" if forced else "cut", fallback)


def _largest_piece_rule(adj, mask, area, edges=None):
    """Move every piece of a side but its largest to the other side.

    On a connected graph this ends with both sides connected: a moved piece
    touches the other side (the graph is connected), so it joins one of that
    side's pieces and the total number of pieces drops at every change. On a
    disconnected graph (not given by the recursion) it stops when a change
    no longer lowers that number. ``edges`` (row, col), each edge once, when
    given, answers the common case (both sides already connected) in one pass.
    """
    if edges is not None:
        # The common case in one call: both sides connected (two pieces in all once
        # the cut edges are gone), as the loop below would find on its first pass.
        row, col = edges
        kept = mask[row] == mask[col]
        n = mask.size
        uncut = sp.csr_matrix((np.ones(int(kept.sum())), (row[kept], col[kept])), shape=(n, n))
        if connected_components(uncut, directed=False)[0] == 2:
            return mask
    mask = mask.copy()
    best = np.inf
    while True:
        pieces = []
        for side in (True, False):
            idx = np.flatnonzero(mask == side)
            if idx.size == 0:
                return mask
            n_comp, comp = connected_components(adj[idx][:, idx], directed=False)
            pieces.append((idx, n_comp, comp))
        total = pieces[0][1] + pieces[1][1]
        if total == 2 or total >= best:
            return mask
        best = total
        for side, (idx, n_comp, comp) in zip((True, False), pieces):
            if n_comp <= 1:
                continue
            piece_area = np.bincount(comp, weights=area[idx], minlength=n_comp)
            mask[idx[comp != int(np.argmax(piece_area))]] = not side
            # The other side changed: recount before moving its pieces.
            break


def sweep_directions(count, dim):
    """``(count, dim)``: unit vectors, the same on every call (seeded)."""
    d = np.random.default_rng(12345).normal(size=(count, dim))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _ranked_sweeps(graph, columns, balance, min_side, size, min_size, near_tie, rank=None):
    """Every column's best sweep cut with its column, in the order they are preferred:
    lowest ratio first (the first column of equal ratios), or with ``near_tie`` the
    tied cut with the largest smaller side first; with ``rank`` (callable(SweepCut) ->
    float) the lowest rank first."""
    found = [(cheeger_sweep(graph, y, min_side=min_side, balance=balance, size=size,
                            min_size=min_size), y) for y in columns]
    if rank is not None:
        keys = [rank(sweep) if np.isfinite(sweep.ratio) else np.inf for sweep, _ in found]
        return [found[i] for i in sorted(range(len(found)), key=lambda i: (keys[i], i))]
    order = sorted(range(len(found)), key=lambda i: (found[i][0].ratio, i))
    lowest = found[order[0]][0].ratio
    if near_tie and np.isfinite(lowest):
        tied = [i for i in order if found[i][0].ratio <= lowest * (1 + near_tie)]
        pick = max(tied, key=lambda i: (min(found[i][0].volume), -found[i][0].ratio))
        order.remove(pick)
        order.insert(0, pick)
    return [found[i] for i in order]


def first_valid(sweeps, connect, size=None, min_size=0.0):
    """The first preferred sweep whose sides, once made connected, both keep ``min_size``.

    Making the sides connected moves every piece of a side but its largest to
    the other side, which can leave a thin side below the smallest part (a
    finely meshed speck held by a sharp crease was the whole cut of a hand):
    the next column's cut is taken then, rather than none.

    Parameters
    ----------
    sweeps : list of (SweepCut, y) pairs, preferred first (non-empty).
    connect : callable(mask) -> mask, the connectivity rule.
    size : (n,) float array or None, and min_size : float, as in :func:`best_cut`.

    Returns
    -------
    (SweepCut, y, mask): the chosen sweep, its column and its connected mask; the
    first sweep when no sweep keeps ``min_size``.
    """
    preferred = None
    for sweep, y in sweeps:
        mask = connect(sweep.mask)
        if size is None or min_size <= 0 or min(size[mask].sum(), size[~mask].sum()) >= min_size:
            return sweep, y, mask
        preferred = preferred or (sweep, y, mask)
    assert preferred is not None, "no sweep to choose from"
    return preferred


def best_cut(adjacency, *, n_vectors=2, solver="auto", seed=0, volume=None, area=None,
             min_side=1, multi_sweep=False, initial=None, normalize=True, balance=1.0,
             forced_ratio=np.inf, forced_balance=None, mass=None, near_tie=0.0, directions=0,
             size=None, min_size=0.0, rank=None):
    """Best 2-way normalized Cheeger cut of a connected graph.

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix, connected, n >= 2.
    n_vectors : int >= 2, eigenvectors in the embedding.
    solver, seed, initial : see :func:`meshlab_spectral.core.spectral.spectral_embedding`.
    volume : (n,) float array, optional, node volumes (weighted degree by default).
    area : (n,) float array, optional, face areas for the connectivity rule.
    min_side : int, smallest side in nodes.
    multi_sweep : bool
        Sweep along every non-constant embedding column (row-normalised) and
        keep the lowest ratio, instead of column 1 only.
    normalize : bool, Ng-Jordan-Weiss row normalisation.
    balance : float, see :func:`meshlab_spectral.core.cheeger.cheeger_sweep`.
    forced_ratio : float
        When the best ratio at ``balance`` exceeds this (the graph has no
        natural part boundary), the cut is chosen again from the same sweep
        orderings with the exponent ``forced_balance``.
    forced_balance : float, optional, the exponent of such forced cuts.
    mass : (n,) float array, optional, the embedding's mass matrix (weighted
        degree by default; see :func:`~meshlab_spectral.core.spectral.spectral_embedding`).
    near_tie : float >= 0
        Cuts whose ratio is within this fraction of the lowest count as tied;
        of those, the one with the largest smaller side wins (a leg rather than a
        hoof when the two cost about the same). 0: the lowest ratio.
    directions : int >= 0
        With ``multi_sweep``, also sweep along this many fixed directions of the
        embedding (unit combinations of its non-constant columns, the same for
        every part). Eigenvectors of nearly equal eigenvalues turn freely within
        their span when the mesh changes a little; the best cut over many
        directions of the span does not depend on how they turned.
    size : (n,) float array, optional, and min_size : float
        Neither side of a swept cut may weigh less than ``min_size`` in
        ``size`` (faces, or area), on top of ``min_side`` nodes.
    rank : callable(SweepCut) -> float, optional: the columns' cuts are preferred by
        the lowest rank instead of the lowest ratio (``near_tie`` not read).

    Returns
    -------
    mask : (n,) bool array, one side of the cut.
    ratio : float, the ratio at ``balance`` (also for a forced cut).
    cut : float
    y : (n,) float array, the sweep weight that gave the cut.
    forced : bool, whether the cut was re-chosen at ``forced_balance``.
    """
    n = adjacency.shape[0]
    if area is None:
        area = np.ones(n)
    if multi_sweep and n_vectors > 2:
        vals, vecs = spectral_embedding(adjacency, n_vectors, solver=solver, seed=seed,
                                        initial=initial, mass=mass)
        emb = normalize_rows(vecs) if normalize else vecs
        columns = [emb[:, j] for j in range(1, emb.shape[1])]
        if directions and emb.shape[1] > 2:
            columns += [emb[:, 1:] @ u for u in sweep_directions(directions, emb.shape[1] - 1)]
    else:
        y, _, _ = fiedler_vector(adjacency, n_vectors, solver=solver, seed=seed,
                                 initial=initial, normalize=normalize, mass=mass)
        columns = [y]

    graph = sweep_graph(adjacency, volume)  # once for every column and both exponents

    def connected(sweep_mask):
        mask = _largest_piece_rule(adjacency, sweep_mask, area, edges=(graph.row, graph.col))
        return sweep_mask if mask.all() or not mask.any() else mask

    def choose(p):
        sweeps = _ranked_sweeps(graph, columns, p, min_side, size, min_size, near_tie, rank)
        return first_valid(sweeps, connected, size, min_size), min(s.ratio for s, _ in sweeps)

    (sweep, y, mask), lowest = choose(balance)
    # Forced when no column has a natural boundary (ranked by ratio, the chosen cut's).
    forced = forced_balance is not None and (sweep.ratio if rank is None else lowest) \
        > forced_ratio
    if forced:
        (sweep, y, mask), _ = choose(forced_balance)
    if mask is sweep.mask and not forced:
        return mask, sweep.ratio, sweep.cut, y, forced
    return (mask, cheeger_ratio(adjacency, mask, volume, balance), cut_weight(adjacency, mask),
            y, forced)
