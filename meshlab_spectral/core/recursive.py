"""Stage 5: recursive 2-way Cheeger cuts and the binary hierarchy they build.

Every node of the hierarchy is a set of faces. A *leaf* is split by
computing the spectral face weight ``y`` on its subgraph and the best sweep
cut; splits are performed greedily, one leaf at a time, in a priority order
(``split_order``):

- ``"faces"``: the leaf with the most faces first (the paper's recursion);
- ``"area"``: the leaf with the largest surface area first;
- ``"cheeger"``: the leaf whose best cut has the lowest Cheeger ratio first.

Because each leaf's candidate cut depends only on the leaf, the splits of a
run to K segments begin with the splits of a run to any k < K: the
hierarchy keeps them all, and :meth:`Hierarchy.labels` reads off any coarser
segmentation without recomputation.

Connected components come first: a leaf whose subgraph is disconnected is
split, at ratio 0, into its largest component (by area) and the rest.

When a cut leaves one side in several pieces, every piece but the side's
largest is moved to the other side (it is only adjacent to the other side),
repeated until both sides are connected or nothing changes; the reported
ratio is that of the final sides.

Stopping rule (``n_segments=None``): a leaf is split only when its best cut
has ``score = ratio * sqrt(n_leaf_faces) <= max_score`` and both sides keep at
least ``min_faces`` faces; ``score`` is roughly independent of the
tessellation density (a cut through ``P / h`` edges of a part of ``a / h**2``
faces). The recursion also stops at ``max_segments``.

Forced cuts (``n_segments`` given): when the count asks for more parts than
the mesh has natural boundaries, some leaf must be cut although its best cut
scores above ``forced_score``. Such a cut is chosen with a smaller balance
exponent (``forced_balance``): it cuts off a small piece rather than halving
a part through its middle, which is how people segment (a fish's body stays
whole), and a wrong small cut costs little in every benchmark metric.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .cheeger import cut_weight, node_volume
from ..errors import ParameterError

if TYPE_CHECKING:
    from .._types import ArrayLike, Progress, SparseMatrix


from .bisection import Candidate, CutRule, NO_CUT, significance_of
from .hierarchy import Hierarchy, HierarchyNode, Split

__all__ = ["Frontier", "recursive_bisection", "significance_of", "Natural"]


class Frontier:
    """The leaves of a growing hierarchy, each with its (cached) candidate cut."""

    def __init__(self, adjacency, area, volume, node_faces, rule, size=None, mass=None,
                 lengths=None):
        self.a = adjacency
        self.lengths = lengths
        self.area, self.volume, self.node_faces = area, volume, node_faces
        self.size = node_faces if size is None else size
        self.mass = mass
        self.rule = rule
        n = adjacency.shape[0]
        root = HierarchyNode(0, -1, np.arange(n, dtype=np.int64), float(area.sum()), 0)
        self.hierarchy = Hierarchy(n_faces=int(node_faces.sum()), nodes=[root])
        self.leaves = {0}
        self._cands, self._subgraphs = {}, {}

    def size_of(self, leaf):
        return float(self.size[self.hierarchy.nodes[leaf].faces].sum())

    def smaller_side(self, leaf):
        """Area of the smaller side of the leaf's candidate cut."""
        area = self.area[self.hierarchy.nodes[leaf].faces]
        mask = self.candidate(leaf).mask
        return min(float(area[mask].sum()), float(area[~mask].sum()))

    def share(self, leaf):
        """The smaller side's share of the whole surface's area (:func:`significance_of`)."""
        return self.smaller_side(leaf) / self.hierarchy.nodes[0].area

    def _subgraph(self, leaf):
        if leaf not in self._subgraphs:
            idx = self.hierarchy.nodes[leaf].faces
            sub = self.a[idx][:, idx]
            self._subgraphs[leaf] = (sub,) + connected_components(sub, directed=False)
        return self._subgraphs[leaf]

    def disconnected(self, leaf):
        return self.hierarchy.nodes[leaf].faces.size > 1 and self._subgraph(leaf)[1] > 1

    def candidate(self, leaf):
        """The leaf's candidate: its largest component against the rest if it is
        disconnected (ratio 0), else the rule's spectral cut."""
        if leaf in self._cands:
            return self._cands[leaf]
        idx = self.hierarchy.nodes[leaf].faces
        if idx.size < 2:
            c = NO_CUT
        else:
            sub, n_comp, comp = self._subgraph(leaf)
            if n_comp > 1:
                piece_area = np.bincount(comp, weights=self.area[idx], minlength=n_comp)
                c = Candidate(comp == int(np.argmax(piece_area)), 0.0, 0.0, 0.0, "component",
                              length=0.0, crease=0.0)
            else:
                lengths = None if self.lengths is None else self.lengths[idx][:, idx]
                c = self.rule.candidate(sub, self.area[idx],
                                        None if self.volume is None else self.volume[idx],
                                        self.size[idx],
                                        None if self.mass is None else self.mass[idx],
                                        self.hierarchy.solve_seconds, lengths=lengths,
                                        total_area=self.hierarchy.nodes[0].area)
                mask = c.mask if c.mask is not None else c.fallback
                if lengths is not None and mask is not None:
                    c.length = cut_weight(lengths, mask)
                    c.crease = c.cut / c.length if c.length > 0 else 0.0
        self._cands[leaf] = c
        return c

    def use_fallback(self, leaf):
        c = self._cands[leaf]
        c.mask = c.fallback

    def split(self, leaf):
        """Perform the leaf's candidate cut; record the split in the hierarchy."""
        hier = self.hierarchy
        c, node = self._cands.pop(leaf), hier.nodes[leaf]
        sides = []
        for side_mask in (c.mask, ~c.mask):
            faces = node.faces[side_mask]
            child = HierarchyNode(len(hier.nodes), leaf, faces, float(self.area[faces].sum()),
                                  node.depth + 1)
            hier.nodes.append(child)
            sides.append(child.id)
        node.children = tuple(sides)
        sizes = tuple(int(self.node_faces[hier.nodes[i].faces].sum()) for i in sides)
        hier.splits.append(Split(node=leaf, children=tuple(sides), ratio=float(c.ratio),
                                 score=float(c.score), cut=float(c.cut), sizes=sizes,
                                 areas=(hier.nodes[sides[0]].area, hier.nodes[sides[1]].area),
                                 kind=c.kind, length=float(c.length), crease=float(c.crease)))
        self.leaves.remove(leaf)
        self.leaves.update(sides)
        self._subgraphs.pop(leaf, None)


def recursive_bisection(adjacency: SparseMatrix, n_segments: int | None = None, *,
                        area: ArrayLike | None = None, volume: ArrayLike | None = None,
                        split_order: str = "faces", n_vectors: int = 2, solver: str = "auto",
                        seed: int = 0, min_faces: int = 1, max_score: float = np.inf,
                        max_segments: int = 64, multi_sweep: bool = False,
                        normalize: bool = True,
                        progress: Progress | None = None, node_faces: ArrayLike | None = None,
                        balance: float = 1.0, forced_score: float = np.inf,
                        forced_balance: float | None = None, size: ArrayLike | None = None,
                        min_size: float | None = None, mass: ArrayLike | None = None,
                        lengths: SparseMatrix | None = None, explore: float = 1.0,
                        one_hierarchy: bool = False, stop_rule: str = "skip",
                        near_tie: float = 0.0, directions: int = 0,
                        significance: tuple | None = None, max_significance: float = np.inf,
                        rank_exponents: tuple | None = None) -> Hierarchy:
    """Segment a graph by repeated 2-way Cheeger cuts.

    Parameters
    ----------
    adjacency : (n, n) sparse symmetric similarity matrix.
    n_segments : int, optional
        Number of segments to produce; ``None`` applies the stopping rule.
    area : (n,) float array, face areas (for ``split_order="area"`` and the
        connectivity rule); ones when omitted.
    volume : (n,) float array, optional node volumes (weighted degree by default).
    split_order : {"faces", "area", "cheeger"}
    n_vectors, solver, seed, multi_sweep, normalize : see :func:`best_cut`.
    min_faces : int, smallest side of a cut, in faces.
    max_score : float, stopping threshold on ``ratio * sqrt(n_leaf)`` (auto mode).
    max_segments : int, cap of the automatic mode's count (the explored finer
        levels may go beyond it, up to 64).
    progress : callable(n_done, n_total), optional; ``n_total`` is None in automatic mode.
    balance : float, exponent of the generalised Cheeger ratio (1 = Cheeger).
    forced_score, forced_balance : float
        With ``n_segments`` given, a leaf whose best cut scores above
        ``forced_score`` has no natural part boundary, yet may have to be cut
        to reach the count: such a cut is re-chosen with the smaller exponent
        ``forced_balance``, which favours cutting off a small piece over
        splitting the part through its middle (a wrong small cut disagrees
        with a person's segmentation on far fewer face pairs). Ignored by the
        automatic mode, which does not make such cuts at all.
    node_faces : (n,) int array, faces per node (coarsened graphs); ones by default.
    size : (n,) float array, optional; what a node weighs for ``min_size``,
        the stopping score and ``split_order="faces"``: ``node_faces`` by
        default, or area fractions (tessellation-independent).
    min_size : float, smallest side in the unit of ``size`` (default ``min_faces``).
    mass : (n,) float array, optional, the embedding's mass (default: weighted degree).
    stop_rule : {"skip", "first"}, automatic mode: pass over a leaf whose best
        cut scores above ``max_score`` and go on with the others, or stop at
        the first such cut in split order (see :func:`_next_split`).
    one_hierarchy : bool
        Build the same hierarchy with and without a count: natural cuts
        (cheapest first) before forced ones, forced cuts in both modes. The
        automatic mode then stops at the first split that is not natural (a fallback,
        not :class:`Natural`) and keeps the deeper levels: ``n_segments=K`` is its level K.
    explore : float, automatic mode: after stopping, also record the cuts
        scoring up to ``explore * max_score`` (at most twice the chosen count
        plus two leaves), for finer levels; 1 records nothing more.
    lengths : (n, n) sparse matrix, optional, the geometric length of each link
        (same pattern as ``adjacency``): every split then records its length and
        crease strength.
    near_tie, directions : see :func:`~.bisection.best_cut`; ``near_tie``
        also orders the leaves (``split_order="cheeger"``): of the cuts within
        ``near_tie`` of the cheapest, the one with the largest smaller side goes first.
    significance, max_significance : exponents ``(c, s)`` and threshold of the automatic
        mode's rule by :func:`significance_of` (:class:`Natural`); None: ``max_score``.
    rank_exponents : exponents ``(c, s)`` of :func:`significance_of` that rank the cuts
        with ``split_order="significance"``: between leaves and between a leaf's columns.

    Returns
    -------
    Hierarchy
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    n = a.shape[0]
    area = np.ones(n) if area is None else np.asarray(area, np.float64)
    nf = np.ones(n, np.int64) if node_faces is None else np.asarray(node_faces, np.int64)
    _check_request(split_order, rank_exponents, lengths, n_segments, n)
    rule = CutRule(n_vectors=n_vectors, solver=solver, seed=seed, multi_sweep=multi_sweep,
                   normalize=normalize, balance=balance,
                   min_size=min_faces if min_size is None else min_size,
                   forced_score=forced_score,
                   forced_balance=forced_balance if n_segments is not None or one_hierarchy
                   else None, near_tie=near_tie,
                   directions=directions,
                   significance=rank_exponents if split_order == "significance" else None)
    vol = node_volume(a, volume) if volume is not None else None
    front = Frontier(a, area, vol, nf, rule,
                     size=None if size is None else np.asarray(size, np.float64),
                     mass=None if mass is None else np.asarray(mass, np.float64),
                     lengths=None if lengths is None else sp.csr_matrix(lengths, dtype=np.float64))
    natural = Natural(max_score, significance, max_significance)
    if one_hierarchy:
        _grow_one_hierarchy(front, split_order, n_segments, natural, max_segments, progress)
    else:
        _grow(front, split_order, n_segments, natural, max_segments, stop_rule, explore,
              progress)
    _finish(front, n_segments, size)
    return front.hierarchy


def _check_request(split_order, rank_exponents, lengths, n_segments, n):
    """ParameterError for an order or a count :func:`recursive_bisection` cannot serve."""
    if split_order not in ("faces", "area", "cheeger", "significance"):
        raise ParameterError("split_order must be 'faces', 'area', 'cheeger' or 'significance', "
                             f"got {split_order!r}")
    if split_order == "significance" and (rank_exponents is None or lengths is None):
        raise ParameterError("split_order='significance' needs rank_exponents "
                             "and the links' lengths")
    if n_segments is not None and not 1 <= n_segments <= n:
        raise ParameterError(f"n_segments={n_segments} must be between 1 and the number of faces ({n})")


class Natural:
    """The automatic mode's test of a leaf's candidate: is it a natural split?

    Components always are; a cut taken as a fallback never is. Without
    ``significance``: a cut (not a forced one) scoring at most ``max_score``. With
    it: a cut or forced cut whose :func:`significance_of` is at most
    ``max_significance``.
    """

    def __init__(self, max_score, significance=None, max_significance=np.inf):
        self.max_score, self.significance = float(max_score), significance
        self.max_significance = float(max_significance)

    def widened(self, factor):
        """The same test with thresholds ``factor`` times higher (``explore``)."""
        return Natural(self.max_score * factor, self.significance, self.max_significance * factor)

    def __call__(self, front, leaf):
        c = front.candidate(leaf)
        if c.kind == "component":
            return True
        if c.mask is None or c.fallback is not None:
            return False
        if self.significance is None:
            return c.kind == "cut" and c.score <= self.max_score
        return significance_of(c.score, c.crease, front.share(leaf), self.significance) \
            <= self.max_significance


def _finish(front, n_segments, size):
    """Why an automatic result is one part; or the error when a count was not reached."""
    if n_segments is None and not front.hierarchy.splits:
        # Automatic mode kept the mesh whole: say why (its candidate is known already).
        c = front.candidate(0)
        front.hierarchy.whole_cut = (c.kind if c.fallback is None else "small side",
                                     float(c.score))
    if n_segments is not None and len(front.leaves) < n_segments:
        min_size = front.rule.min_size
        smallest = (f"{2 * min_size:g} faces" if size is None
                    else f"{200 * min_size / float(np.sum(size)):.2g} % of the area")
        raise ParameterError(
            f"could only make {len(front.leaves)} segments of the requested {n_segments} "
            f"(parts smaller than {smallest} are not split)")


def _grow(front, split_order, n_segments, natural, max_segments, stop_rule, explore, progress):
    """Split until ``n_segments`` leaves or the stopping rule; in automatic mode then
    record finer levels (cuts up to ``explore`` x the threshold)."""
    target = n_segments if n_segments is not None else max_segments
    while len(front.leaves) < target:
        leaf = _next_split(front, split_order, n_segments, natural, stop_rule)
        if leaf is None:
            break
        front.split(leaf)
        if progress is not None:
            progress(len(front.leaves), n_segments)
    front.hierarchy.n_chosen = len(front.leaves)
    if n_segments is None and explore > 1:
        # Keep going past the stopping point (cuts up to explore x the threshold):
        # finer levels for labels_at() / labels_at_score() without recomputing.
        limit = min(max(max_segments, 64), 2 * len(front.leaves) + 2)
        while len(front.leaves) < limit:
            leaf = _next_split(front, split_order, None, natural.widened(explore), stop_rule)
            if leaf is None:
                break
            front.split(leaf)


def _grow_one_hierarchy(front, split_order, n_segments, natural, max_segments, progress):
    """Split in count mode (natural cuts first, then forced ones) until ``n_segments``
    leaves, or, in automatic mode, until a little past the first split that is not
    natural: the count there (at most ``max_segments``) is the automatic result, the
    deeper levels are kept for labels_at()."""
    hier = front.hierarchy
    goal = n_segments if n_segments is not None else max(max_segments, 64)
    chosen = None
    while len(front.leaves) < goal:
        leaf = _next_split(front, split_order, goal, natural, forced_last=True)
        if leaf is None:
            break
        if chosen is None and (not natural(front, leaf) or len(front.leaves) >= max_segments):
            chosen = len(front.leaves)
            if n_segments is None:
                goal = min(goal, 2 * chosen + 2)  # explore a few levels further
                if len(front.leaves) >= goal:
                    break
        front.split(leaf)
        if progress is not None:
            progress(len(front.leaves), n_segments)
    if n_segments is not None:
        hier.n_chosen = len(front.leaves)
    else:
        hier.n_chosen = chosen if chosen is not None else min(len(front.leaves), max_segments)


def _next_split(front, split_order, n_segments, natural, stop_rule="skip", forced_last=False):
    """The leaf to split next, or None to stop.

    Disconnected leaves come first (zero-cost component splits), then the
    leaves in ``split_order``; the first whose candidate may be made wins. In
    automatic mode a cut that is not ``natural`` (a :class:`Natural`) is not made: with
    ``stop_rule="skip"`` that leaf is passed over and the others go on, with
    ``"first"`` the recursion stops at the first such cut in the order. With a
    count and no allowed cut left, the cheapest cut rejected for its small side
    is taken rather than falling short of the count.
    """
    def priority(leaf):
        if split_order == "faces":
            return (-front.size_of(leaf), leaf)
        if split_order == "area":
            return (-front.hierarchy.nodes[leaf].area, leaf)
        c = front.candidate(leaf)
        if split_order == "significance":
            key = 0.0 if c.kind == "component" else significance_of(
                c.ratio, c.crease, front.share(leaf) if c.mask is not None else 1.0,
                front.rule.significance)
            return ((c.kind == "forced") if forced_last else False, key, leaf)
        return ((c.kind == "forced") if forced_last else False, c.ratio, leaf)

    order = sorted(front.leaves, key=priority)
    if front.rule.near_tie and split_order == "cheeger":
        _tied_leaf_first(front, order, forced_last)
    for leaf in [x for x in order if front.disconnected(x)] + order:
        c = front.candidate(leaf)
        if c.mask is None:
            continue
        if n_segments is None and c.kind == "cut" and not natural(front, leaf):
            if stop_rule == "first":
                return None  # the next cut in order is not natural: stop here
            continue
        return leaf
    if n_segments is not None:
        # Every leaf's candidate exists at this point (the loop above made them),
        # and a fallback is a sweep's mask, so both of its sides are non-empty.
        spare = [leaf for leaf in order if front.candidate(leaf).fallback is not None]
        if spare:
            leaf = min(spare, key=lambda x: (front.candidate(x).ratio, x))
            front.use_fallback(leaf)
            return leaf
    return None


def _tied_leaf_first(front, order, forced_last):
    """Near-ties between leaves (``near_tie``): of the cuts that may be made next whose
    ratio is within ``near_tie`` of the lowest, the one with the largest smaller side (by
    area) goes first in ``order`` (in place), so the order of two cuts of about the same
    cost does not follow a triangulation's noise but which part is larger."""
    # Every leaf with a cut may take part, natural or not: the automatic mode then stops
    # where a deep run (any threshold) would cross its threshold, so an automatic result
    # stays a prefix of the deep hierarchy (benchmarks/auto_rules.py relies on it).
    def may_go(leaf):
        c = front.candidate(leaf)
        return c.mask is not None and not front.disconnected(leaf) \
            and not (forced_last and c.kind == "forced")

    ready = [leaf for leaf in order if may_go(leaf)]
    if len(ready) < 2:
        return
    lowest = min(front.candidate(leaf).ratio for leaf in ready)
    tied = [leaf for leaf in ready
            if front.candidate(leaf).ratio <= lowest * (1 + front.rule.near_tie)]

    pick = max(tied, key=front.smaller_side)  # the first of equal sides: the lower ratio
    order.remove(pick)
    order.insert(0, pick)
