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

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .cheeger import cheeger_ratio, cheeger_sweep, cut_weight, node_volume
from ..errors import ParameterError
from .spectral import fiedler_vector, normalize_rows, spectral_embedding

__all__ = ["HierarchyNode", "Split", "Hierarchy", "recursive_bisection", "best_cut"]


@dataclass
class HierarchyNode:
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
    """

    node: int
    children: tuple
    ratio: float
    score: float
    cut: float
    sizes: tuple
    areas: tuple
    kind: str


@dataclass
class Hierarchy:
    """The binary split hierarchy of a segmentation.

    Attributes
    ----------
    n_faces : int, faces of the mesh.
    nodes : list of HierarchyNode, the root is ``nodes[0]``.
    splits : list of Split, in the order performed.
    face_map : (n_faces,) int array or None
        When the recursion ran on a coarsened graph, node ``faces`` index its
        aggregates and ``face_map`` gives each face's aggregate.
    """

    n_faces: int
    nodes: list = field(default_factory=list)
    splits: list = field(default_factory=list)
    face_map: np.ndarray | None = None
    solve_seconds: list = field(default_factory=lambda: [0.0, 0.0])

    @property
    def max_segments(self):
        """Number of segments after every recorded split."""
        return len(self.splits) + 1

    def labels(self, n_segments=None):
        """Face labels after the first ``n_segments - 1`` splits.

        Parameters
        ----------
        n_segments : int, optional; all recorded splits when omitted.

        Returns
        -------
        (n_faces,) int64 array, labels 0..n_segments-1 numbered by each
        segment's smallest face index.
        """
        if n_segments is None:
            n_segments = self.max_segments
        if not 1 <= n_segments <= self.max_segments:
            raise ParameterError(
                f"n_segments={n_segments} not in the hierarchy (1..{self.max_segments})")
        leaves = {0}
        for s in self.splits[: n_segments - 1]:
            leaves.remove(s.node)
            leaves.update(s.children)
        labels = np.empty(self.nodes[0].faces.size, np.int64)
        for i, node in enumerate(sorted(leaves)):
            labels[self.nodes[node].faces] = i
        if self.face_map is not None:
            labels = labels[self.face_map]
        return canonical_labels(labels)


def canonical_labels(labels):
    """Renumber labels 0..k-1 in order of each label's first face."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(first.size, np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[inverse.ravel()]


@dataclass
class _Candidate:
    mask: np.ndarray | None  # None: leaf cannot be split
    ratio: float
    score: float
    cut: float
    kind: str
    y: np.ndarray | None = None
    fallback: np.ndarray | None = None  # a rejected (too small) cut, used only if nothing else splits


def _largest_piece_rule(adj, mask, area, max_rounds=4):
    """Move every piece of a side but its largest to the other side."""
    mask = mask.copy()
    for _ in range(max_rounds):
        changed = False
        for side in (True, False):
            idx = np.flatnonzero(mask == side)
            if idx.size == 0:
                return mask
            n_comp, comp = connected_components(adj[idx][:, idx], directed=False)
            if n_comp <= 1:
                continue
            piece_area = np.bincount(comp, weights=area[idx], minlength=n_comp)
            keep = int(np.argmax(piece_area))
            move = idx[comp != keep]
            mask[move] = not side
            changed = True
        if not changed:
            break
    return mask


def best_cut(adjacency, *, n_vectors=2, solver="auto", seed=0, volume=None, area=None,
             min_side=1, multi_sweep=False, initial=None, normalize=True, balance=1.0,
             forced_ratio=np.inf, forced_balance=None):
    """Best 2-way normalized Cheeger cut of a connected graph.

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix, connected, n >= 2.
    n_vectors : int >= 2, eigenvectors in the embedding.
    solver, seed, initial : see :func:`meshlab_spectral.spectral.spectral_embedding`.
    volume : (n,) float array, optional, node volumes (weighted degree by default).
    area : (n,) float array, optional, face areas for the connectivity rule.
    min_side : int, smallest side in nodes.
    multi_sweep : bool
        Sweep along every non-constant embedding column (row-normalised) and
        keep the lowest ratio, instead of column 1 only.
    normalize : bool, Ng-Jordan-Weiss row normalisation.
    balance : float, see :func:`meshlab_spectral.cheeger.cheeger_sweep`.
    forced_ratio : float
        When the best ratio at ``balance`` exceeds this (the graph has no
        natural part boundary), the cut is chosen again from the same sweep
        orderings with the exponent ``forced_balance``.
    forced_balance : float, optional, the exponent of such forced cuts.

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
                                        initial=initial)
        emb = normalize_rows(vecs) if normalize else vecs
        columns = [emb[:, j] for j in range(1, emb.shape[1])]
    else:
        y, _, _ = fiedler_vector(adjacency, n_vectors, solver=solver, seed=seed,
                                 initial=initial, normalize=normalize)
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


def recursive_bisection(adjacency, n_segments=None, *, area=None, volume=None,
                        split_order="faces", n_vectors=2, solver="auto", seed=0,
                        min_faces=1, max_score=np.inf, max_segments=64,
                        multi_sweep=False, normalize=True, warm_start=True, progress=None,
                        node_faces=None, balance=1.0, forced_score=np.inf, forced_balance=None):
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
    max_segments : int, cap of the automatic mode.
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
        Used for ``split_order="faces"``, ``min_faces`` and the stopping score.

    Returns
    -------
    Hierarchy
    """
    a = sp.csr_matrix(adjacency, dtype=np.float64)
    n = a.shape[0]
    if area is None:
        area = np.ones(n)
    area = np.asarray(area, np.float64)
    vol_all = node_volume(a, volume)
    nf = np.ones(n, np.int64) if node_faces is None else np.asarray(node_faces, np.int64)
    if split_order not in ("faces", "area", "cheeger"):
        raise ParameterError(f"split_order must be 'faces', 'area' or 'cheeger', got {split_order!r}")
    target = n_segments if n_segments is not None else max_segments
    if n_segments is not None and not 1 <= n_segments <= n:
        raise ParameterError(f"n_segments={n_segments} must be between 1 and the number of faces ({n})")
    root = HierarchyNode(0, -1, np.arange(n, dtype=np.int64), float(area.sum()), 0)
    hier = Hierarchy(n_faces=int(nf.sum()), nodes=[root])
    cands = {}
    parent_y = {}
    leaves = {0}

    subgraphs = {}

    def subgraph(node_id):
        if node_id not in subgraphs:
            idx = hier.nodes[node_id].faces
            sub = a[idx][:, idx]
            subgraphs[node_id] = (sub,) + connected_components(sub, directed=False)
        return subgraphs[node_id]

    def disconnected(node_id):
        return hier.nodes[node_id].faces.size > 1 and subgraph(node_id)[1] > 1

    def candidate(node_id):
        if node_id in cands:
            return cands[node_id]
        node = hier.nodes[node_id]
        idx = node.faces
        if idx.size < 2:
            cands[node_id] = _Candidate(None, np.inf, np.inf, 0.0, "none")
            return cands[node_id]
        sub, n_comp, comp = subgraph(node_id)
        if n_comp > 1:
            piece_area = np.bincount(comp, weights=area[idx], minlength=n_comp)
            mask = comp == int(np.argmax(piece_area))
            cands[node_id] = _Candidate(mask, 0.0, 0.0, 0.0, "component")
            return cands[node_id]
        n_node_faces = int(nf[idx].sum())
        if n_node_faces < 2 * min_faces:
            cands[node_id] = _Candidate(None, np.inf, np.inf, 0.0, "none")
            return cands[node_id]
        min_side = max(1, int(np.ceil(min_faces * idx.size / n_node_faces)))
        init = None
        if warm_start and node_id in parent_y:
            init = parent_y[node_id]
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        mask, ratio, cut, y, forced = best_cut(
            sub, n_vectors=n_vectors, solver=solver, seed=seed,
            volume=vol_all[idx] if volume is not None else None, area=area[idx],
            min_side=min_side, multi_sweep=multi_sweep, initial=init, normalize=normalize,
            balance=balance, forced_ratio=forced_score / np.sqrt(n_node_faces),
            forced_balance=forced_balance if n_segments is not None else None)
        hier.solve_seconds[0] += time.perf_counter() - t_wall
        hier.solve_seconds[1] += time.process_time() - t_cpu
        small = min(nf[idx][mask].sum(), nf[idx][~mask].sum())
        fallback = None
        if small < min_faces:
            fallback, mask = mask, None
        score = ratio * np.sqrt(n_node_faces)
        cands[node_id] = _Candidate(mask, ratio, score, cut, "forced" if forced else "cut", y,
                                    fallback)
        return cands[node_id]

    def priority(node_id):
        node = hier.nodes[node_id]
        if split_order == "faces":
            return (-int(nf[node.faces].sum()), node_id)
        if split_order == "area":
            return (-node.area, node_id)
        c = candidate(node_id)
        return (c.ratio, node_id)

    while len(leaves) < target:
        chosen = None
        order = sorted(leaves, key=priority)
        # Zero-cost component splits always come first, whatever the order.
        comp_first = [leaf for leaf in order if disconnected(leaf)]
        for leaf in comp_first + order:
            c = candidate(leaf)
            if c.mask is None:
                continue
            if n_segments is None and c.kind == "cut" and c.score > max_score:
                continue
            chosen = leaf
            break
        if chosen is None and n_segments is not None:
            # No cut respects min_faces: rather than fail short of the requested
            # count, take the cheapest rejected cut (only reached in that case;
            # the loop above has made every leaf's candidate, and a fallback is a
            # sweep's mask, so both of its sides are non-empty).
            spare = [leaf for leaf in order if cands[leaf].fallback is not None]
            if spare:
                chosen = min(spare, key=lambda leaf: (cands[leaf].ratio, leaf))
                cands[chosen].mask = cands[chosen].fallback
        if chosen is None:
            break
        c = cands[chosen]
        node = hier.nodes[chosen]
        sides = []
        for side_mask in (c.mask, ~c.mask):
            faces = node.faces[side_mask]
            child = HierarchyNode(len(hier.nodes), chosen, faces, float(area[faces].sum()),
                                  node.depth + 1)
            hier.nodes.append(child)
            sides.append(child.id)
            if c.y is not None:
                parent_y[child.id] = c.y[side_mask]
        node.children = tuple(sides)
        hier.splits.append(Split(
            node=chosen, children=tuple(sides), ratio=float(c.ratio), score=float(c.score),
            cut=float(c.cut),
            sizes=(int(nf[hier.nodes[sides[0]].faces].sum()),
                   int(nf[hier.nodes[sides[1]].faces].sum())),
            areas=(hier.nodes[sides[0]].area, hier.nodes[sides[1]].area), kind=c.kind))
        leaves.remove(chosen)
        leaves.update(sides)
        del cands[chosen]
        subgraphs.pop(chosen, None)
        if progress is not None:
            progress(len(leaves), n_segments)
    if n_segments is not None and len(leaves) < n_segments:
        raise ParameterError(
            f"could only make {len(leaves)} segments of the requested {n_segments} "
            f"(parts smaller than {2 * min_faces} faces are not split)")
    return hier
