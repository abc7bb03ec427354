"""Stage 2: the face dual graph and its similarity weights.

Faces are nodes. Two faces are linked when they share a *manifold* edge, an
edge used by exactly two faces. Boundary edges (one face) link nothing;
non-manifold edges (three or more faces) also link nothing, so a fan of faces
around such an edge is only connected through its other edges (pymeshlab's
curvature filter refuses such meshes anyway; see ``meshlab_spectral.meshlab``).

Weights
-------
``paper_weights`` is the published rule: a pair of adjacent faces gets 0.1
when it lies in the hyperbolic band ``0.25 < SI <= 0.5`` and 1 otherwise.
"The shape index of the two adjacent faces" is read as *both* faces in the
band (``band_rule="both"``); ``"either"`` and ``"mean"`` (the mean of the two
shape indices in the band) are available. Flat faces have no shape index and
are never in the band.

``edge_weights`` generalises it for the other presets: the shape-index factor
times an optional concavity factor from the dihedral angle and an optional
shared-edge-length factor, so the cut cost approaches a boundary length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = [
    "FaceAdjacency",
    "face_adjacency",
    "face_normals",
    "dihedral_angles",
    "in_band",
    "paper_weights",
    "edge_weights",
    "similarity_matrix",
    "HYPERBOLIC_BAND",
]

HYPERBOLIC_BAND = (0.25, 0.5)


@dataclass(frozen=True)
class FaceAdjacency:
    """Manifold adjacency of a triangle mesh.

    Attributes
    ----------
    pairs : (n_pairs, 2) int64 array
        Face indices ``(f, g)``, ``f < g``, sharing a manifold edge.
    edges : (n_pairs, 2) int64 array
        The shared edge's vertex indices, ``edges[:, 0] < edges[:, 1]``.
    n_boundary_edges : int
        Edges used by one face.
    nonmanifold_edges : (n, 2) int64 array
        Edges used by three or more faces.
    boundary_edges : (n_boundary_edges, 2) int64 array, the vertices of each boundary edge.
    boundary_faces : (n_boundary_edges,) int64 array, the face of each boundary edge.
    nonmanifold_faces : list of int64 arrays, the faces around each non-manifold edge.
    """

    pairs: np.ndarray
    edges: np.ndarray
    n_boundary_edges: int
    nonmanifold_edges: np.ndarray
    boundary_edges: np.ndarray = None
    boundary_faces: np.ndarray = None
    nonmanifold_faces: list = None


def face_adjacency(faces):
    """Face pairs across manifold edges, found with a sort-based edge table.

    Parameters
    ----------
    faces : (n_faces, 3) int array

    Returns
    -------
    FaceAdjacency
    """
    f = np.asarray(faces, dtype=np.int64)
    n_faces = f.shape[0]
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    owner = np.repeat(np.arange(n_faces, dtype=np.int64), 3)
    order = np.lexsort((owner, hi, lo))
    lo, hi, owner = lo[order], hi[order], owner[order]
    new = np.ones(lo.size, dtype=bool)
    new[1:] = (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, lo.size))
    two = starts[counts == 2]
    pairs = np.stack([owner[two], owner[two + 1]], axis=1)
    # A face listing the same edge twice (degenerate) would pair with itself.
    keep = pairs[:, 0] != pairs[:, 1]
    pairs, two = pairs[keep], two[keep]
    edges = np.stack([lo[two], hi[two]], axis=1)
    many = starts[counts > 2]
    one = starts[counts == 1]
    return FaceAdjacency(
        pairs=pairs,
        edges=edges,
        n_boundary_edges=int(one.size),
        nonmanifold_edges=np.stack([lo[many], hi[many]], axis=1),
        boundary_edges=np.stack([lo[one], hi[one]], axis=1),
        boundary_faces=owner[one],
        nonmanifold_faces=[np.unique(owner[s:s + c]) for s, c in zip(many, counts[counts > 2])],
    )


def face_normals(vertices, faces):
    """Unit face normals (right-hand rule), shape (n_faces, 3)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)


def dihedral_angles(vertices, faces, adjacency, normals=None):
    """Signed exterior dihedral angle per adjacent pair, in radians.

    Positive on a convex edge, negative on a concave one (outward normals),
    0 where the two faces are coplanar; range [-pi, pi].

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    adjacency : FaceAdjacency
    normals : (n_faces, 3) float array, optional

    Returns
    -------
    (n_pairs,) float64 array.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    if normals is None:
        normals = face_normals(v, f)
    p, q = adjacency.pairs[:, 0], adjacency.pairs[:, 1]
    n1, n2 = normals[p], normals[q]
    cos = np.clip((n1 * n2).sum(axis=1), -1.0, 1.0)
    angle = np.arccos(cos)
    # Convex when the other face's centroid lies behind this face's plane.
    c1 = v[f[p]].mean(axis=1)
    c2 = v[f[q]].mean(axis=1)
    side = ((c2 - c1) * n1).sum(axis=1)
    return np.where(side > 0, -angle, angle)


def in_band(si, band=HYPERBOLIC_BAND):
    """``band[0] < si <= band[1]``; NaN (flat faces) is never in the band."""
    si = np.asarray(si, np.float64)
    with np.errstate(invalid="ignore"):
        return (si > band[0]) & (si <= band[1])


def paper_weights(si, adjacency, band=HYPERBOLIC_BAND, rule="both", low=0.1, high=1.0):
    """The published similarity: ``low`` for a pair in the hyperbolic band, else ``high``.

    Parameters
    ----------
    si : (n_faces,) float array, shape index with NaN on flat faces.
    adjacency : FaceAdjacency
    band : (float, float), the half-open band ``(lo, hi]``.
    rule : {"both", "either", "mean"}
        How the two faces' shape indices are read (see module doc).
    low, high : float

    Returns
    -------
    (n_pairs,) float64 array of weights.
    """
    p, q = adjacency.pairs[:, 0], adjacency.pairs[:, 1]
    if rule == "both":
        hyper = in_band(si[p], band) & in_band(si[q], band)
    elif rule == "either":
        hyper = in_band(si[p], band) | in_band(si[q], band)
    elif rule == "mean":
        hyper = in_band(0.5 * (si[p] + si[q]), band)
    else:
        raise ValueError(f"band_rule must be 'both', 'either' or 'mean', got {rule!r}")
    return np.where(hyper, low, high).astype(np.float64)


def edge_weights(vertices, faces, adjacency, si, *, si_rule="both", band=HYPERBOLIC_BAND,
                 band_weight=0.1, concavity=0.0, convexity=0.0, edge_length=False,
                 normals=None):
    """Similarity weights of the presets: shape-index factor x concavity x length.

    Parameters
    ----------
    vertices, faces, adjacency, si : as in :func:`paper_weights`.
    si_rule : {"both", "either", "mean", None}
        Shape-index rule; ``None`` switches the paper's factor off.
    band_weight : float, the factor for pairs in the band (the paper's 0.1).
    concavity : float >= 0
        Strength of the dihedral factor ``exp(-concavity * theta / pi)`` on
        concave edges of exterior angle ``theta``; 0 switches it off.
    convexity : float >= 0
        The same factor on convex edges (usually much weaker, or 0).
    edge_length : bool
        Multiply by the shared edge's length divided by the mean edge
        length, so a cut's cost is its boundary length.
    normals : (n_faces, 3) float array, optional

    Returns
    -------
    (n_pairs,) float64 array, all > 0.
    """
    if si_rule is None:
        w = np.ones(adjacency.pairs.shape[0])
    else:
        w = paper_weights(si, adjacency, band=band, rule=si_rule, low=band_weight, high=1.0)
    if concavity or convexity:
        theta = dihedral_angles(vertices, faces, adjacency, normals=normals)
        scale = np.where(theta < 0, concavity, convexity)
        w = w * np.exp(-scale * np.abs(theta) / np.pi)
    if edge_length:
        v = np.asarray(vertices, np.float64)
        length = np.linalg.norm(v[adjacency.edges[:, 0]] - v[adjacency.edges[:, 1]], axis=1)
        mean = length.mean() if length.size else 1.0
        w = w * (length / mean)
    # Strictly positive weights keep the graph's connectivity intact.
    return np.maximum(w, 1e-12)


def similarity_matrix(adjacency, weights, n_faces):
    """Symmetric sparse similarity matrix A with zero diagonal.

    Parameters
    ----------
    adjacency : FaceAdjacency
    weights : (n_pairs,) float array
    n_faces : int

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_faces, n_faces), float64.
    """
    p, q = adjacency.pairs[:, 0], adjacency.pairs[:, 1]
    rows = np.concatenate([p, q])
    cols = np.concatenate([q, p])
    data = np.concatenate([weights, weights]).astype(np.float64)
    return sp.csr_matrix((data, (rows, cols)), shape=(n_faces, n_faces))
