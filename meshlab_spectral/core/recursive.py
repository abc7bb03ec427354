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

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .cheeger import cheeger_ratio, cheeger_sweep, cut_weight, node_volume
from ..errors import ParameterError
from .spectral import fiedler_vector, normalize_rows, spectral_embedding
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Labels, Progress, SparseMatrix

__all__ = ["HierarchyNode", "Split", "Hierarchy", "Candidate", "CutRule", "Frontier",
           "recursive_bisection", "best_cut"]


@dataclass(eq=False, repr=False)
class HierarchyNode(ShortRepr):
    """A set of faces in the binary hierarchy.

    Attributes
    ----------
    id : int
    parent : int, -1 for the root.
    faces : (n,) int64 array of face indices, sorted.
    area : float, total area of the faces.
    depth : int
    children : tuple of two node ids, or None for a leaf.
    """

    id: int
    parent: int
    faces: np.ndarray
    area: float
    depth: int
    children: tuple | None = None


@dataclass(frozen=True)
class Split:
    """One performed split, in the order the recursion made it.

    Attributes
    ----------
    node, children : the split node and its two children (ids).
    ratio : float, normalized Cheeger ratio of the cut (0 for components).
    score : float, the stopping statistic ``ratio * sqrt(n_node_faces)``.
    cut : float, weight of the cut edges.
    sizes : (int, int), faces on each side.
    areas : (float, float), area of each side.
    kind : "cut", "forced" (made at ``forced_balance``, see
        :func:`recursive_bisection`) or "component".
    length : float, geometric length of the cut in the weights' length unit
        (average radii with ``volume="area"``, else mean edge lengths; NaN
        when the recursion was given no lengths).
    crease : float, ``cut / length``: the mean similarity factor along the cut,
        about 1 through smooth surface, near 0 along concave creases (NaN
        without lengths, 0 for components).
    """

    node: int
    children: tuple
    ratio: float
    score: float
    cut: float
    sizes: tuple
    areas: tuple
    kind: str
    length: float = float("nan")
    crease: float = float("nan")


@dataclass(eq=False, repr=False)
class Hierarchy(ShortRepr):
    """The binary split hierarchy of a segmentation.

    Attributes
    ----------
    n_faces : int, faces of the mesh.
    nodes : list of HierarchyNode, the root is ``nodes[0]``.
    splits : list of Split, in the order performed (a parent before its children).
    face_map : (n_faces,) int array or None
        When the recursion ran on a coarsened graph, node ``faces`` index its
        aggregates and ``face_map`` gives each face's aggregate.
    n_chosen : int, the number of segments the run settled on (the requested
        count, or where the stopping rule stopped); splits after it explore
        finer levels.
    whole_cut : (kind, score) of the best cut of the whole mesh when the automatic mode did
        not make it (``kind`` "cut", "small side" or "none"), else None: why a
        result of one part is one part.
    """

    n_faces: int
    nodes: list = field(default_factory=list)
    splits: list = field(default_factory=list)
    face_map: np.ndarray | None = None
    solve_seconds: list = field(default_factory=lambda: [0.0, 0.0])
    n_chosen: int | None = None
    whole_cut: tuple | None = None

    @property
    def max_segments(self) -> int:
        """Number of segments after every recorded split."""
        return len(self.splits) + 1

    def labels(self, n_segments: int | None = None) -> Labels:
        """Node labels after the first ``n_segments - 1`` splits.

        Parameters
        ----------
        n_segments : int, optional; the chosen level when omitted.

        Returns
        -------
        (n_nodes,) int64 array, labels 0..n_segments-1 numbered by each
        segment's smallest node index (nodes: faces of the graph the
        recursion ran on; :meth:`Segmentation.labels_at` maps to input faces).
        """
        if n_segments is None:
            n_segments = self.n_chosen or self.max_segments
        if not 1 <= n_segments <= self.max_segments:
            raise ParameterError(
                f"n_segments={n_segments} not in the hierarchy (1..{self.max_segments})")
        return self._labels_of(range(n_segments - 1))

    def splits_at_score(self, max_score: float) -> list[int]:
        """Indices of the splits a threshold on the stopping score keeps.

        A split is kept when its score is at most ``max_score`` (components
        always) and its parent's split was kept: the automatic rule applied
        to the recorded hierarchy.
        """
        kept, alive = [], {0}
        for i, s in enumerate(self.splits):
            if s.node in alive and (s.kind == "component" or s.score <= max_score):
                kept.append(i)
                alive.update(s.children)
        return kept

    def labels_at_score(self, max_score: float) -> Labels:
        """Node labels with the splits kept by :meth:`splits_at_score`."""
        return self._labels_of(self.splits_at_score(max_score))

    def leaf_ids(self, n_segments: int | None = None) -> Labels:
        """The hierarchy node (leaf at that level) holding each graph node, shape (n,)."""
        if n_segments is None:
            n_segments = self.n_chosen or self.max_segments
        return self._leaves_of(range(int(n_segments) - 1))

    def _leaves_of(self, split_indices):
        leaves = {0}
        for i in split_indices:
            s = self.splits[i]
            leaves.remove(s.node)
            leaves.update(s.children)
        ids = np.empty(self.nodes[0].faces.size, np.int64)
        for node in leaves:
            ids[self.nodes[node].faces] = node
        return ids if self.face_map is None else ids[self.face_map]

    def _labels_of(self, split_indices):
        return canonical_labels(self._leaves_of(split_indices))


def canonical_labels(labels: ArrayLike) -> Labels:
    """Renumber labels 0..k-1 in order of each label's first face."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(first.size, np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[inverse.ravel()]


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
    y : (n_leaf_nodes,) float array, the sweep weight (warm start of the children).
    fallback : a cut rejected for its too small side, used only when nothing
        else can be split and a count must be reached.
    length, crease : see :class:`Split`.
    """

    mask: np.ndarray | None
    ratio: float
    score: float
    cut: float
    kind: str
    y: np.ndarray | None = None
    fallback: np.ndarray | None = None
    length: float = float("nan")
    crease: float = float("nan")


NO_CUT = Candidate(None, np.inf, np.inf, 0.0, "none")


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

    def candidate(self, sub, area, volume, size, mass, initial, timer):
        """The candidate cut of one connected leaf.

        Parameters
        ----------
        sub : (n, n) csr_matrix, the leaf's subgraph (connected).
        area, size : (n,) arrays of the leaf's nodes (size: faces or area fraction).
        volume, mass : (n,) arrays or None (weighted degree).
        initial : warm-start vector or None.
        timer : list [wall, cpu] the eigensolve time is added to.
        """
        leaf_size = float(size.sum())
        if leaf_size < 2 * self.min_size:
            return NO_CUT
        min_side = max(1, int(np.ceil(self.min_size * area.size / leaf_size)))
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        mask, ratio, cut, y, forced = best_cut(
            sub, n_vectors=self.n_vectors, solver=self.solver, seed=self.seed, volume=volume,
            area=area, min_side=min_side, multi_sweep=self.multi_sweep, initial=initial,
            normalize=self.normalize, balance=self.balance,
            forced_ratio=self.forced_score / np.sqrt(leaf_size),
            forced_balance=self.forced_balance, mass=mass)
        timer[0] += time.perf_counter() - t_wall
        timer[1] += time.process_time() - t_cpu
        small = min(size[mask].sum(), size[~mask].sum())
        fallback = None
        if small < self.min_size:
            fallback, mask = mask, None
        return Candidate(mask, ratio, ratio * np.sqrt(leaf_size), cut,
                         "forced" if forced else "cut", y, fallback)


class Frontier:
    """The leaves of a growing hierarchy, each with its (cached) candidate cut."""

    def __init__(self, adjacency, area, volume, node_faces, rule, warm_start, size=None,
                 mass=None, lengths=None):
        self.a = adjacency
        self.lengths = lengths
        self.area, self.volume, self.node_faces = area, volume, node_faces
        self.size = node_faces if size is None else size
        self.mass = mass
        self.rule, self.warm_start = rule, warm_start
        n = adjacency.shape[0]
        root = HierarchyNode(0, -1, np.arange(n, dtype=np.int64), float(area.sum()), 0)
        self.hierarchy = Hierarchy(n_faces=int(node_faces.sum()), nodes=[root])
        self.leaves = {0}
        self._cands, self._subgraphs, self._parent_y = {}, {}, {}

    def size_of(self, leaf):
        return float(self.size[self.hierarchy.nodes[leaf].faces].sum())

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
                init = self._parent_y.get(leaf) if self.warm_start else None
                c = self.rule.candidate(sub, self.area[idx],
                                        None if self.volume is None else self.volume[idx],
                                        self.size[idx],
                                        None if self.mass is None else self.mass[idx], init,
                                        self.hierarchy.solve_seconds)
                mask = c.mask if c.mask is not None else c.fallback
                if self.lengths is not None and mask is not None:
                    c.length = cut_weight(self.lengths[idx][:, idx], mask)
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
            if c.y is not None:
                self._parent_y[child.id] = c.y[side_mask]
        node.children = tuple(sides)
        sizes = tuple(int(self.node_faces[hier.nodes[i].faces].sum()) for i in sides)
        hier.splits.append(Split(node=leaf, children=tuple(sides), ratio=float(c.ratio),
                                 score=float(c.score), cut=float(c.cut), sizes=sizes,
                                 areas=(hier.nodes[sides[0]].area, hier.nodes[sides[1]].area),
                                 kind=c.kind, length=float(c.length), crease=float(c.crease)))
        self.leaves.remove(leaf)
        self.leaves.update(sides)
        self._subgraphs.pop(leaf, None)


def _largest_piece_rule(adj, mask, area):
    """Move every piece of a side but its largest to the other side.

    On a connected graph this ends with both sides connected: a moved piece
    touches the other side (the graph is connected), so it joins one of that
    side's pieces and the total number of pieces drops at every change. On a
    disconnected graph (not given by the recursion) it stops when a change
    no longer lowers that number.
    """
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


def best_cut(adjacency, *, n_vectors=2, solver="auto", seed=0, volume=None, area=None,
             min_side=1, multi_sweep=False, initial=None, normalize=True, balance=1.0,
             forced_ratio=np.inf, forced_balance=None, mass=None):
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
    else:
        y, _, _ = fiedler_vector(adjacency, n_vectors, solver=solver, seed=seed,
                                 initial=initial, normalize=normalize, mass=mass)
        columns = [y]

    def sweep_columns(p):
        best = None
        for y in columns:
            sweep = cheeger_sweep(adjacency, y, volume=volume, min_side=min_side, balance=p)
            if best is None or sweep.ratio < best[0].ratio:
                best = (sweep, y)
        return best

    sweep, y = sweep_columns(balance)
    forced = forced_balance is not None and sweep.ratio > forced_ratio
    if forced:
        sweep, y = sweep_columns(forced_balance)
    mask = _largest_piece_rule(adjacency, sweep.mask, area)
    if mask.all() or not mask.any():
        mask = sweep.mask
    if mask is sweep.mask and not forced:
        return mask, sweep.ratio, sweep.cut, y, forced
    return (mask, cheeger_ratio(adjacency, mask, volume, balance), cut_weight(adjacency, mask),
            y, forced)


def recursive_bisection(adjacency: SparseMatrix, n_segments: int | None = None, *,
                        area: ArrayLike | None = None, volume: ArrayLike | None = None,
                        split_order: str = "faces", n_vectors: int = 2, solver: str = "auto",
                        seed: int = 0, min_faces: int = 1, max_score: float = np.inf,
                        max_segments: int = 64, multi_sweep: bool = False,
                        normalize: bool = True, warm_start: bool = True,
                        progress: Progress | None = None, node_faces: ArrayLike | None = None,
                        balance: float = 1.0, forced_score: float = np.inf,
                        forced_balance: float | None = None, size: ArrayLike | None = None,
                        min_size: float | None = None, mass: ArrayLike | None = None,
                        lengths: SparseMatrix | None = None, explore: float = 1.0,
                        one_hierarchy: bool = False,
                        stop_rule: str = "skip") -> Hierarchy:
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
    warm_start : bool, start each child's eigensolve from the parent's ``y``.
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
        automatic mode then stops at the first split that is not natural (forced,
        a fallback, or scoring above ``max_score``) and keeps the deeper levels,
        so a run to ``n_segments=K`` gives exactly the automatic run's level K.
    explore : float, automatic mode: after stopping, also record the cuts
        scoring up to ``explore * max_score`` (at most twice the chosen count
        plus two leaves), for finer levels; 1 records nothing more.
    lengths : (n, n) sparse matrix, optional, the geometric length of each link
        (same pattern as ``adjacency``): every split then records its length and
        crease strength.

    Returns
    -------
    Hierarchy
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    n = a.shape[0]
    area = np.ones(n) if area is None else np.asarray(area, np.float64)
    nf = np.ones(n, np.int64) if node_faces is None else np.asarray(node_faces, np.int64)
    if split_order not in ("faces", "area", "cheeger"):
        raise ParameterError(f"split_order must be 'faces', 'area' or 'cheeger', got {split_order!r}")
    if n_segments is not None and not 1 <= n_segments <= n:
        raise ParameterError(f"n_segments={n_segments} must be between 1 and the number of faces ({n})")
    rule = CutRule(n_vectors=n_vectors, solver=solver, seed=seed, multi_sweep=multi_sweep,
                   normalize=normalize, balance=balance,
                   min_size=min_faces if min_size is None else min_size,
                   forced_score=forced_score,
                   forced_balance=forced_balance if n_segments is not None or one_hierarchy
                   else None)
    vol = node_volume(a, volume) if volume is not None else None
    front = Frontier(a, area, vol, nf, rule, warm_start,
                     size=None if size is None else np.asarray(size, np.float64),
                     mass=None if mass is None else np.asarray(mass, np.float64),
                     lengths=None if lengths is None else sp.csr_matrix(lengths, dtype=np.float64))
    if one_hierarchy:
        _grow_one_hierarchy(front, split_order, n_segments, max_score, max_segments, progress)
    else:
        _grow(front, split_order, n_segments, max_score, max_segments, stop_rule, explore,
              progress)
    if n_segments is None and not front.hierarchy.splits:
        # Automatic mode kept the mesh whole: say why (its candidate is known already).
        c = front.candidate(0)
        front.hierarchy.whole_cut = (c.kind if c.fallback is None else "small side",
                                     float(c.score))
    if n_segments is not None and len(front.leaves) < n_segments:
        smallest = (f"{2 * rule.min_size:g} faces" if size is None
                    else f"{200 * rule.min_size / float(np.sum(size)):.2g} % of the area")
        raise ParameterError(
            f"could only make {len(front.leaves)} segments of the requested {n_segments} "
            f"(parts smaller than {smallest} are not split)")
    return front.hierarchy


def _grow(front, split_order, n_segments, max_score, max_segments, stop_rule, explore, progress):
    """Split until ``n_segments`` leaves or the stopping rule; in automatic mode then
    record finer levels (cuts up to ``explore`` x the threshold)."""
    target = n_segments if n_segments is not None else max_segments
    while len(front.leaves) < target:
        leaf = _next_split(front, split_order, n_segments, max_score, stop_rule)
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
            leaf = _next_split(front, split_order, None, explore * max_score, stop_rule)
            if leaf is None:
                break
            front.split(leaf)


def _grow_one_hierarchy(front, split_order, n_segments, max_score, max_segments, progress):
    """Split in count mode (natural cuts first, then forced ones) until ``n_segments``
    leaves, or, in automatic mode, until a little past the first split that is not
    natural: the count there (at most ``max_segments``) is the automatic result, the
    deeper levels are kept for labels_at()."""
    hier = front.hierarchy
    goal = n_segments if n_segments is not None else max(max_segments, 64)
    chosen = None
    while len(front.leaves) < goal:
        leaf = _next_split(front, split_order, goal, max_score, forced_last=True)
        if leaf is None:
            break
        c = front.candidate(leaf)
        natural = c.kind == "component" or (c.kind == "cut" and c.fallback is None
                                            and c.score <= max_score)
        if chosen is None and (not natural or len(front.leaves) >= max_segments):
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


def _next_split(front, split_order, n_segments, max_score, stop_rule="skip", forced_last=False):
    """The leaf to split next, or None to stop.

    Disconnected leaves come first (zero-cost component splits), then the
    leaves in ``split_order``; the first whose candidate may be made wins. In
    automatic mode a cut scoring above ``max_score`` is not natural: with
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
        return ((c.kind == "forced") if forced_last else False, c.ratio, leaf)

    order = sorted(front.leaves, key=priority)
    for leaf in [x for x in order if front.disconnected(x)] + order:
        c = front.candidate(leaf)
        if c.mask is None:
            continue
        if n_segments is None and c.kind == "cut" and c.score > max_score:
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
