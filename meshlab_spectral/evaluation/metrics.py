"""Segmentation metrics of the Princeton Segmentation Benchmark (Chen, Golovinskiy
& Funkhouser 2009), and the 3D Normalized Probabilistic Rand Index (Benhabiles
et al. 2010). numpy/scipy only.

Every metric compares a segmentation ``a`` (the one evaluated) with a
reference ``b`` on the same mesh; labels are any integers, one per face.
Conventions follow the benchmark's own evaluation code:

- **Rand Index** is reported as ``1 - RI`` over unordered face pairs,
  unweighted, from the contingency table::

      1 - RI = (sum_i C(a_i, 2) + sum_j C(b_j, 2) - 2 sum_ij C(n_ij, 2)) / C(N, 2)

  (the benchmark's code divides by an integer-rounded ``(N - 1) / 2``; we use
  the exact ``C(N, 2)``, a relative difference below ``1 / N``).
- **Hamming distance** (Huang & Dom), area-weighted: each reference segment
  is matched with the evaluated segment that overlaps it most;
  ``Rm = (area - sum_j overlap(match(j), j)) / area`` (missing rate),
  ``Rf`` the same the other way (false alarm rate), ``HD = (Rm + Rf) / 2``.
- **Cut Discrepancy**: cut vertices are the endpoints of interior edges
  between faces of different segments; the distance of each cut vertex of
  one segmentation to the nearest cut vertex of the other is measured along
  mesh edges (Dijkstra), averaged over the cut vertices of both, divided by
  the mesh's average radius; a cut vertex that cannot reach the other cuts
  (another component) counts FLT_MAX, as in the benchmark's code. When either
  segmentation has no cut (a single segment) CD is undefined: NaN, and
  averages skip it (as the benchmark's code returns no entry).
- **GCE / LCE** (Martin et al.), every face counted once, with the local
  refinement error ``E(a, b, f) = 1 - area(R(a, f) & R(b, f)) / area(R(a, f))``
  (the variant the benchmark plots; ``GCE_faces``/``LCE_faces`` use face
  counts instead of areas);
  ``GCE = min(sum_f E(a, b, f), sum_f E(b, a, f)) / N``,
  ``LCE = sum_f min(E(a, b, f), E(b, a, f)) / N``. As in the benchmark's
  code, both are 0 when either segmentation has one segment or one segment
  per face.
- **3D-NPRI**: ``PRI(a, {b_k}) = mean_k RI(a, b_k)`` (the probabilistic Rand
  index is linear in the references), normalised as
  ``(PRI - E[PRI]) / (1 - E[PRI])``. The expected index uses a constant
  co-membership probability ``p0`` for every face pair: the mean, over all
  reference segmentations of the data set, of the fraction of face pairs in
  the same segment (:func:`same_segment_fraction`). Then
  ``E[PRI] = p0 * P + (1 - p0) * (1 - P)`` with ``P`` the mean same-segment
  fraction of this model's references.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..core.dual_graph import face_adjacency
from ..core.shape_index import face_areas, mesh_scale

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats, NDArray, SparseMatrix

__all__ = [
    "contingency",
    "rand_index_error",
    "same_segment_fraction",
    "hamming_distance",
    "consistency_error",
    "cut_vertices",
    "cut_distance_field",
    "cut_discrepancy",
    "npri",
    "npri_from_terms",
    "MeshEvaluator",
    "METRICS",
]

METRICS = ("RI_error", "HD", "Rm", "Rf", "CD", "GCE", "LCE", "NPRI", "GCE_faces", "LCE_faces")


def _relabel(labels):
    return np.unique(np.asarray(labels).ravel(), return_inverse=True)[1].ravel()


def contingency(a: ArrayLike, b: ArrayLike, weights: ArrayLike | None = None) -> sp.csr_matrix:
    """Contingency table of two labelings.

    Parameters
    ----------
    a, b : (n,) int arrays
    weights : (n,) float array, optional (counts by default).

    Returns
    -------
    table : scipy.sparse.csr_matrix, shape (n_a, n_b); entry (i, j) is the
        count (or weight) of elements with ``a == i`` and ``b == j`` (labels
        renumbered 0.. in sorted order).
    """
    ia, ib = _relabel(a), _relabel(b)
    w = np.ones(ia.size) if weights is None else np.asarray(weights, np.float64)
    return sp.csr_matrix((w, (ia, ib)), shape=(ia.max() + 1, ib.max() + 1))


def _pairs(x):
    x = np.asarray(x, np.float64)
    return (x * (x - 1) / 2).sum()


def same_segment_fraction(labels: ArrayLike) -> float:
    """Fraction of unordered face pairs in the same segment, in [0, 1]."""
    n = np.asarray(labels).size
    return float(_pairs(np.bincount(_relabel(labels))) / (n * (n - 1) / 2))


def rand_index_error(a: ArrayLike, b: ArrayLike) -> float:
    """``1 - RI`` of two labelings of the same faces, in [0, 1] (0 = identical partitions)."""
    a = np.asarray(a).ravel()
    b = np.asarray(b).ravel()
    if a.shape != b.shape:
        raise ValueError(f"labelings differ in length: {a.size} vs {b.size}")
    n = a.size
    if n < 2:
        return 0.0
    t = contingency(a, b)
    both = _pairs(t.data)
    sa = _pairs(np.asarray(t.sum(axis=1)).ravel())
    sb = _pairs(np.asarray(t.sum(axis=0)).ravel())
    return float(max(sa + sb - 2 * both, 0.0) / (n * (n - 1) / 2))


def hamming_distance(a: ArrayLike, b: ArrayLike, areas: ArrayLike) -> tuple[float, float, float]:
    """Area-weighted Hamming distance of ``a`` (evaluated) against ``b`` (reference).

    Returns
    -------
    HD, Rm, Rf : floats in [0, 1].
    """
    t = contingency(a, b, areas).toarray()
    total = t.sum()
    rm = (total - t.max(axis=0).sum()) / total
    rf = (total - t.max(axis=1).sum()) / total
    return float((rm + rf) / 2), float(rm), float(rf)


def consistency_error(a: ArrayLike, b: ArrayLike,
                      areas: ArrayLike | None = None) -> tuple[float, float]:
    """Global and Local Consistency Errors (Martin et al.), as the benchmark's code computes them.

    Every face counts once (the frequencies are face counts); the refinement
    error of a face is measured in face counts, or, with ``areas``, in areas:
    ``E(a, b, f) = 1 - |R(a, f) & R(b, f)| / |R(a, f)|`` with ``|.|`` the area.
    The benchmark reports both; the area variant is the one it plots.

    Parameters
    ----------
    a, b : (n,) int arrays
    areas : (n,) float array, optional

    Returns
    -------
    GCE, LCE : floats in [0, 1]; both 0 when either segmentation has one
    segment or one segment per face (as in the benchmark's code).
    """
    a = np.asarray(a).ravel()
    b = np.asarray(b).ravel()
    n = a.size
    t = contingency(a, b).tocoo()
    na, nb = t.shape
    if na in (1, n) or nb in (1, n):
        return 0.0, 0.0
    nij = t.data
    if areas is None:
        inter, size_a, size_b = nij, np.bincount(_relabel(a)), np.bincount(_relabel(b))
    else:
        w = contingency(a, b, areas).tocsr()
        inter = np.asarray(w[t.row, t.col]).ravel()
        size_a = np.asarray(w.sum(axis=1)).ravel()
        size_b = np.asarray(w.sum(axis=0)).ravel()
    e12 = 1 - inter / size_a[t.row]
    e21 = 1 - inter / size_b[t.col]
    gce = min((nij * e12).sum(), (nij * e21).sum()) / n
    lce = (nij * np.minimum(e12, e21)).sum() / n
    return float(gce), float(lce)


def cut_vertices(labels: ArrayLike, adjacency) -> NDArray:
    """Vertices on a cut: endpoints of interior edges between different segments.

    Parameters
    ----------
    labels : (n_faces,) int array
    adjacency : FaceAdjacency of the mesh

    Returns
    -------
    (n_cut,) int64 array of vertex indices, sorted unique.
    """
    labels = np.asarray(labels)
    diff = labels[adjacency.pairs[:, 0]] != labels[adjacency.pairs[:, 1]]
    return np.unique(adjacency.edges[diff])


def _edge_graph(vertices, faces):
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    # Coincident vertices: a tiny positive length keeps the edge in the graph.
    length = np.maximum(length, 1e-12)
    n = vertices.shape[0]
    g = sp.csr_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n))
    return g + g.T


def cut_distance_field(graph: SparseMatrix, cut: ArrayLike) -> Floats:
    """Distance along mesh edges from every vertex to the nearest vertex of ``cut``.

    Returns
    -------
    (n_vertices,) float array (inf where unreachable; all inf if ``cut`` is empty).
    """
    cut = np.asarray(cut)
    if cut.size == 0:
        return np.full(graph.shape[0], np.inf)
    return dijkstra(graph, directed=False, indices=cut, min_only=True)


#: The benchmark's distance for a vertex that cannot reach the other cuts (FLT_MAX).
UNREACHABLE = float(np.finfo(np.float32).max)


def cut_discrepancy(cut_a: ArrayLike, field_a: ArrayLike, cut_b: ArrayLike, field_b: ArrayLike,
                    radius: float) -> float:
    """Cut Discrepancy from precomputed cuts and their distance fields.

    As the benchmark's code: the mean, over the cut vertices of both
    segmentations, of the distance to the other's nearest cut vertex, over
    the average radius. A cut vertex that cannot reach the other's cuts (on
    another component) counts the benchmark's FLT_MAX, so CD is then huge
    (about 1e37), not 0.

    Parameters
    ----------
    cut_a, cut_b : int arrays, cut vertices of each segmentation.
    field_a, field_b : float arrays, :func:`cut_distance_field` of each.
    radius : float, the mesh's average radius.

    Returns
    -------
    float, NaN when either segmentation has no cut or no distance is finite.
    """
    cut_a, cut_b = np.asarray(cut_a), np.asarray(cut_b)
    field_a, field_b = np.asarray(field_a), np.asarray(field_b)
    if cut_a.size == 0 or cut_b.size == 0:
        return float("nan")
    d = np.concatenate([field_b[cut_a], field_a[cut_b]])
    if not np.isfinite(d).any():
        return float("nan")
    d = np.where(np.isfinite(d), d, UNREACHABLE)
    return float(d.sum() / d.size / radius)


def npri(a: ArrayLike, references: list, p0: float) -> float:
    """3D Normalized Probabilistic Rand Index of ``a`` against a set of references.

    Parameters
    ----------
    a : (n,) int array
    references : list of (n,) int arrays
    p0 : float, expected same-segment probability of a face pair (see module doc).

    Returns
    -------
    float in [-1, 1] (1 = agrees with every reference).
    """
    pri = 1.0 - float(np.mean([rand_index_error(a, r) for r in references]))
    pbar = float(np.mean([same_segment_fraction(r) for r in references]))
    return npri_from_terms(pri, pbar, p0)


def npri_from_terms(pri: float, pbar: float, p0: float) -> float:
    """3D-NPRI from the probabilistic Rand index ``pri`` and the references'
    mean same-segment fraction ``pbar`` (see module doc), for a data-set ``p0``."""
    expected = p0 * pbar + (1 - p0) * (1 - pbar)
    if expected >= 1.0:
        return 0.0
    return float((pri - expected) / (1.0 - expected))


@dataclass
class _Cut:
    vertices: np.ndarray
    field: np.ndarray


class MeshEvaluator:
    """Metrics of many segmentations of one mesh, sharing the mesh's precomputation.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    """

    def __init__(self, vertices, faces):
        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self.areas = face_areas(self.vertices, self.faces)
        self.radius = mesh_scale(self.vertices, self.faces, self.areas)
        self.adjacency = face_adjacency(self.faces)
        self.graph = _edge_graph(self.vertices, self.faces)
        self._cuts = {}

    def cut(self, labels):
        """Cut vertices and distance field of a labeling (cached by content)."""
        labels = np.asarray(labels)
        key = labels.tobytes()
        if key not in self._cuts:
            cv = cut_vertices(labels, self.adjacency)
            self._cuts[key] = _Cut(cv, cut_distance_field(self.graph, cv))
        return self._cuts[key]

    def compare(self, a, b):
        """All pairwise metrics of ``a`` (evaluated) against ``b`` (reference).

        Returns
        -------
        dict with RI_error, HD, Rm, Rf, CD, GCE, LCE (area refinement errors, as the
        benchmark plots them) and GCE_faces, LCE_faces (face-count errors).
        """
        a = np.asarray(a).ravel()
        b = np.asarray(b).ravel()
        n = self.faces.shape[0]
        if a.size != n or b.size != n:
            raise ValueError(f"labelings have {a.size} and {b.size} entries for {n} faces")
        hd, rm, rf = hamming_distance(a, b, self.areas)
        gce, lce = consistency_error(a, b, self.areas)
        gce_f, lce_f = consistency_error(a, b)
        ca, cb = self.cut(a), self.cut(b)
        return {"RI_error": rand_index_error(a, b), "HD": hd, "Rm": rm, "Rf": rf,
                "CD": cut_discrepancy(ca.vertices, ca.field, cb.vertices, cb.field, self.radius),
                "GCE": gce, "LCE": lce, "GCE_faces": gce_f, "LCE_faces": lce_f}

    def evaluate(self, a, references, p0=None):
        """Metrics of ``a`` averaged over ``references`` (CD skipping NaN), plus NPRI.

        Parameters
        ----------
        p0 : float, optional
            Data-set co-membership probability. Without it (it needs the whole
            data set) the result holds NPRI's two ingredients instead: ``PRI``
            and ``Pbar`` (see :func:`npri_from_terms`).

        Returns
        -------
        dict with every name in :data:`METRICS` (``PRI``/``Pbar`` for ``NPRI``
        when ``p0`` is None).
        """
        rows = [self.compare(a, r) for r in references]
        out = {}
        for k in rows[0]:
            vals = np.array([r[k] for r in rows], float)
            ok = vals[~np.isnan(vals)]
            out[k] = float(ok.mean()) if ok.size else float("nan")
        # PRI is the mean Rand index over the references: reuse the pairwise values.
        pri = 1.0 - out["RI_error"]
        pbar = float(np.mean([same_segment_fraction(r) for r in references]))
        if p0 is None:
            out.update(PRI=pri, Pbar=pbar)
        else:
            out["NPRI"] = npri_from_terms(pri, pbar, p0)
        return out
