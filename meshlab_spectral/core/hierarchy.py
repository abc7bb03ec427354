"""Stage 5a: the binary hierarchy of recursive cuts, as data.

Its nodes, the splits in the order they were made, and the labels of any
level read off it without recomputation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Labels

__all__ = ["HierarchyNode", "Split", "Hierarchy", "canonical_labels"]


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
    n = labels.size
    if n and labels.dtype.kind in "iu" and 0 <= labels.min() and labels.max() < 4 * n + 65536:
        # Small non-negative ids (every caller's): each label's first face by a scatter,
        # O(n) instead of np.unique's sort of every face (a tenth of a 1M-face level).
        first_of = np.full(int(labels.max()) + 1, n, np.int64)
        np.minimum.at(first_of, labels, np.arange(n))
        present = np.flatnonzero(first_of < n)
        rank_of = np.empty(first_of.size, np.int64)
        rank_of[present[np.argsort(first_of[present], kind="stable")]] = np.arange(present.size)
        return rank_of[labels]
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(first.size, np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[inverse.ravel()]
