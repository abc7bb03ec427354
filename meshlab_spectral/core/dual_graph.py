"""Stage 2a: the face dual graph.

Faces are nodes. Two faces are linked when they share a *manifold* edge, an
edge used by exactly two faces. Boundary edges (one face) link nothing;
non-manifold edges (three or more faces) also link nothing, so a fan of faces
around such an edge is only connected through its other edges (pymeshlab's
curvature filter refuses such meshes anyway; see ``meshlab_spectral.meshlab``).
:func:`face_links` adds the links of real-world meshes (fans, nearby
components, specks). The weight of each link is :mod:`.weights`' (stage 2b).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from .chunks import by_rows, index_dtype, order_by_pairs
from .reprs import ShortRepr
from .shape_index import face_centers, mesh_scale

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats

__all__ = ["FaceAdjacency", "FaceLinks", "manifold_links", "face_links", "face_adjacency",
           "face_normals", "dihedral_angles", "similarity_matrix", "HYPERBOLIC_BAND",
           "EDGE", "FAN", "NEAR", "SPECK"]


HYPERBOLIC_BAND = (0.25, 0.5)


@dataclass(frozen=True, repr=False)
class FaceAdjacency(ShortRepr):
    """Manifold adjacency of a triangle mesh.

    Attributes
    ----------
    pairs : (n_pairs, 2) int array (int32 below 2**31 faces)
        Face indices ``(f, g)``, ``f < g``, sharing a manifold edge.
    edges : (n_pairs, 2) int array (int32 below 2**31 vertices)
        The shared edge's vertex indices, ``edges[:, 0] < edges[:, 1]``.
    n_boundary_edges : int, the edges used by one face.
    nonmanifold_edges : (n, 2) int array, the edges used by three or more faces.
    boundary_edges : (n_boundary_edges, 2) int array, the vertices of each boundary edge.
    boundary_faces : (n_boundary_edges,) int64 array, the face of each boundary edge.
    nonmanifold_faces : list of int64 arrays, the faces around each non-manifold edge.
    same_direction : (n_pairs,) bool array: both faces walk the shared edge the same
        way (their orientations disagree across it).
    """

    pairs: np.ndarray
    edges: np.ndarray
    n_boundary_edges: int
    nonmanifold_edges: np.ndarray
    boundary_edges: np.ndarray | None = None
    boundary_faces: np.ndarray | None = None
    nonmanifold_faces: list | None = None
    same_direction: np.ndarray | None = None


def face_adjacency(faces: ArrayLike) -> FaceAdjacency:
    """Face pairs across manifold edges, found with a sort-based edge table.

    Parameters
    ----------
    faces : (n_faces, 3) int array

    Returns
    -------
    FaceAdjacency
    """
    f = np.asarray(faces)
    if f.dtype.kind != "i":
        f = f.astype(np.int64)
    n_faces = f.shape[0]
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)  # in the faces' own type (no int64 copy of them)
    lo = np.minimum(a, b)
    forward = a < b  # the face walks its edge from lo to hi
    hi = np.maximum(a, b, out=b)
    # Half-edges in edge order (by (lo, hi), the faces' order within an edge): a sort of
    # packed keys (chunks.order_by_pairs). span: the largest vertex id + 1 (every
    # face's largest id is some edge's hi).
    span = np.int64(f.max(initial=0)) + 1
    order = order_by_pairs(lo, hi, int(span))
    key = lo[order].astype(np.int64)  # one int64 key per edge, lo * span + hi
    del lo
    key *= span
    key += hi[order]
    del hi, b
    forward = forward[order]
    owner = np.floor_divide(order, 3, out=order)  # half-edge i belongs to face i // 3
    del order
    new = np.ones(key.size, dtype=bool)
    new[1:] = key[1:] != key[:-1]
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, key.size))
    two = starts[counts == 2]
    first, second = owner[two], owner[two + 1]
    # Lower face first (np.minimum / np.maximum: the same pairs as a row sort, 4x faster).
    pairs = np.empty((two.size, 2), index_dtype(n_faces))
    np.minimum(first, second, out=pairs[:, 0])
    np.maximum(first, second, out=pairs[:, 1])
    del first, second
    # A face listing the same edge twice (degenerate) would pair with itself.
    keep = pairs[:, 0] != pairs[:, 1]
    if not keep.all():
        pairs, two = pairs[keep], two[keep]
    same = forward[two] == forward[two + 1]
    del forward
    vertex_id = index_dtype(int(span))

    def vertices_of(at):
        return np.stack([key[at] // span, key[at] % span], axis=1).astype(vertex_id)

    many = starts[counts > 2]
    one = starts[counts == 1]
    return FaceAdjacency(
        pairs=pairs,
        edges=vertices_of(two),
        n_boundary_edges=int(one.size),
        nonmanifold_edges=vertices_of(many),
        boundary_edges=vertices_of(one),
        boundary_faces=owner[one],
        nonmanifold_faces=[np.unique(owner[s:s + c]) for s, c in zip(many, counts[counts > 2])],
        same_direction=same,
    )


def face_normals(vertices: ArrayLike, faces: ArrayLike) -> Floats:
    """Unit face normals (right-hand rule), shape (n_faces, 3)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)

    def normal(rows):
        g = f[rows]
        n = np.cross(v[g[:, 1]] - v[g[:, 0]], v[g[:, 2]] - v[g[:, 0]])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(length > 0, length, 1.0)

    return by_rows(normal, f.shape[0])


def dihedral_angles(vertices, faces, adjacency, normals=None, centers=None):
    """Signed exterior dihedral angle per adjacent pair, in radians.

    Positive on a convex edge, negative on a concave one (outward normals),
    0 where the two faces are coplanar; range [-pi, pi].

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    adjacency : FaceAdjacency, FaceLinks or an (n_pairs, 2) int array of face pairs.
    normals : (n_faces, 3) float array, optional
    centers : (n_faces, 3) float array, optional: :func:`~.shape_index.face_centers`,
        when the caller has them already.

    Returns
    -------
    (n_pairs,) float64 array.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    if normals is None:
        normals = face_normals(v, f)
    pairs = adjacency.pairs if hasattr(adjacency, "pairs") else np.asarray(adjacency)
    # Convex when the other face's centroid lies behind this face's plane (centroids
    # once per face, not once per pair: the same values, a third of the work).
    if centers is None:
        centers = face_centers(v, f)

    def signed_angle(rows):
        p, q = pairs[rows, 0], pairs[rows, 1]
        n1, n2 = normals[p], normals[q]
        angle = np.arccos(np.clip((n1 * n2).sum(axis=1), -1.0, 1.0))
        side = ((centers[q] - centers[p]) * n1).sum(axis=1)
        return np.where(side > 0, -angle, angle)

    return by_rows(signed_angle, pairs.shape[0])


#: Kinds of :class:`FaceLinks`.
EDGE, FAN, NEAR, SPECK = 0, 1, 2, 3


@dataclass(frozen=True, repr=False)
class FaceLinks(ShortRepr):
    """Face pairs the similarity graph connects, and what cutting each one costs.

    Attributes
    ----------
    pairs : (n_links, 2) int array of face indices (int32 below 2**31 faces).
    lengths : (n_links,) float64 array, the boundary length a cut through the
        link stands for (the shared edge; sqrt of the smaller face's area for
        links without an edge).
    kind : (n_links,) int8 array: EDGE (a manifold edge), FAN (two faces around
        a non-manifold edge), NEAR (faces of two components within reach of
        each other), SPECK (a small component held by its nearest neighbour).
    edges : (n_links, 2) int array, the vertices of the shared edge of EDGE
        links (``FaceAdjacency.edges``), -1 for the other kinds.
    """

    pairs: np.ndarray
    lengths: np.ndarray | None
    kind: np.ndarray | None
    edges: np.ndarray | None = None


def manifold_links(vertices, adjacency):
    """The manifold edges of ``adjacency`` as FaceLinks (lengths of the shared edges)."""
    v = np.asarray(vertices, np.float64)
    e = adjacency.edges
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) if e.size else np.zeros(0)
    return FaceLinks(adjacency.pairs, length, np.zeros(adjacency.pairs.shape[0], np.int8),
                     np.asarray(e).reshape(-1, 2))


def face_links(vertices, faces, adjacency, areas, *, proximity=0.02, speck_fraction=0.01,
               scale=None, centers=None, n_components=0):
    """Manifold edges plus the links that keep a real-world mesh in one piece.

    - FAN: every pair of faces around a non-manifold edge;
    - NEAR: for every face whose nearest face in another connected component is
      closer than ``proximity`` times the mesh's average radius, a link to it
      (unwelded patches, a lid on a pot, a handle into a body);
    - SPECK: each component smaller than ``speck_fraction`` of the area is
      linked from every face to the nearest face outside it, at any distance,
      so it never becomes a part of its own.

    Parameters
    ----------
    vertices, faces : the working mesh.
    adjacency : FaceAdjacency
    areas : (n_faces,) float array
    proximity : float, reach as a fraction of the average radius (0 = no NEAR links).
    speck_fraction : float, area fraction below which a component is a speck (0 = none).
    scale : float, the average radius (computed when omitted).
    centers : (n_faces, 3) float array, optional: the face centroids, when the caller
        has them already.
    n_components : int, the connected components across manifold edges when the caller
        knows them (0: not known); with 1 the components are not searched again (fans
        can only join them).

    Returns
    -------
    FaceLinks
    """
    from scipy.sparse.csgraph import connected_components

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    base = manifold_links(v, adjacency)
    pairs, lengths, kinds = [base.pairs], [base.lengths], [base.kind]
    # Fans around non-manifold edges.
    for fan, edge in zip(adjacency.nonmanifold_faces or [], adjacency.nonmanifold_edges):
        i, j = np.triu_indices(fan.size, 1)
        pairs.append(np.stack([fan[i], fan[j]], axis=1))
        lengths.append(np.full(i.size, np.linalg.norm(v[edge[0]] - v[edge[1]])))
        kinds.append(np.full(i.size, FAN, np.int8))
    n = f.shape[0]
    n_comp = 1
    if n_components != 1 and (proximity > 0 or speck_fraction > 0):
        p = np.concatenate(pairs)
        a = similarity_matrix(FaceLinks(p, None, None), np.ones(p.shape[0]), n)
        n_comp, comp = connected_components(a, directed=False)
        del a, p
    if n_comp > 1:
        if centers is None:
            centers = face_centers(v, f)
        radius = mesh_scale(v, f, areas, centers=centers) if scale is None else scale
        comp_area = np.bincount(comp, weights=areas, minlength=n_comp)
        speck = comp_area < speck_fraction * comp_area.sum()
        if speck.all():
            speck[:] = False  # nothing else to hold on to
        d, j = _cross_component_nearest(centers, comp, n_comp, reach=proximity * radius,
                                        exact=speck[comp])
        ok = j >= 0
        holds = ok & speck[comp]  # every face of a speck holds its nearest outside face
        close = ok & ~holds & (d <= proximity * radius)
        for idx, kind in ((np.flatnonzero(close), NEAR), (np.flatnonzero(holds), SPECK)):
            if idx.size:
                pairs.append(np.stack([idx, j[idx]], axis=1))
                lengths.append(np.sqrt(np.minimum(areas[idx], areas[j[idx]])))
                kinds.append(np.full(idx.size, kind, np.int8))
    if len(pairs) == 1:  # one connected manifold: the edges are all its links
        return base
    p = np.concatenate(pairs).astype(index_dtype(n))
    p.sort(axis=1)
    edges = np.full((p.shape[0], 2), -1, base.edges.dtype)
    edges[:base.edges.shape[0]] = base.edges
    return FaceLinks(p, np.concatenate(lengths).astype(np.float64), np.concatenate(kinds), edges)


def _cross_component_nearest(centers, comp, n_comp, reach=np.inf, exact=None):
    """For each face, distance to and index of the nearest face centroid in another
    component, where that distance is at most ``reach`` or ``exact`` is set for the face
    (inf and -1 elsewhere).

    One tree of all faces, asked for 16 nearest. The faces that found only their own
    component's (finely meshed components: their 16 nearest are their own) then ask
    :func:`_nearest_in_reach`: a tree per component, asked only by the faces inside its
    bounding box grown by their reach. For a face that wants a face in a finite reach
    that reach is the bound; for one that wants its nearest at any distance (``exact``,
    a speck's faces) the bound is :func:`_upper_bounds` (through up to 32 faces of its
    own component whose nearest outside face is known exactly). On 64 finely meshed
    spheres of 1.3M faces (`benchmarks/component_linking.py`) asking the big tree for
    64 more neighbours, then a tree of everything outside per component, took 18 s,
    and 48 s with every third sphere a speck; now 7.8 s and 15.7 s. (Asking one tree for
    ever more neighbours held k x faces indices: 3.4 GB for a 300k-face mesh and its
    scaled copy.)

    Parameters
    ----------
    centers : (n_faces, 3) float array
    comp : (n_faces,) int array, component of each face, 0..n_comp-1.
    n_comp : int
    reach : float, distances beyond it are not needed (unless ``exact``).
    exact : (n_faces,) bool array, optional: faces that need their nearest at any distance.
    """
    from scipy.spatial import cKDTree

    n = centers.shape[0]
    dist = np.full(n, np.inf)
    idx = np.full(n, -1, np.int64)
    if n_comp < 2 or n == 0:
        return dist, idx
    exact = np.zeros(n, bool) if exact is None else np.asarray(exact, bool)
    anywhere = exact | (not np.isfinite(reach))  # faces that want their nearest at any distance
    tree = cKDTree(centers)
    k = min(16, n)
    d, j = tree.query(centers, k=k)
    d, j = d.reshape(n, k), j.reshape(n, k)
    other = comp[j] != comp[:, None]
    found = other.any(axis=1)
    first = np.argmax(other, axis=1)  # neighbours come sorted by distance
    rows = np.flatnonzero(found)
    keep = anywhere[rows] | (d[rows, first[rows]] <= reach)
    dist[rows[keep]] = d[rows[keep], first[rows[keep]]]
    idx[rows[keep]] = j[rows[keep], first[rows[keep]]]
    # Not found yet: still wanted if at any distance, or if the k nearest are all in reach.
    todo = np.flatnonzero(~found & (anywhere | (d[:, -1] <= reach)))
    del d, j, other
    if k == n or not todo.size:
        return dist, idx
    # Each face's bound: the reach, or (wanted at any distance) a bound known to hold one.
    near, far = todo[~anywhere[todo]], todo[anywhere[todo]]
    bounds = np.concatenate([np.full(near.size, float(reach)),
                             _upper_bounds(centers, comp, tree, far)])
    _nearest_in_reach(centers, comp, n_comp, np.concatenate([near, far]), bounds, dist, idx)
    return dist, idx


def _upper_bounds(centers, comp, tree, faces, samples=32):
    """For each of ``faces``, a distance within which another component's face lies:
    ``min_s |f - s| + D_s`` over up to ``samples`` faces ``s`` of its own component, with
    ``D_s`` the exact distance from ``s`` to the nearest face outside (among its
    ``m + 1`` nearest, ``m`` the component's size); triangle inequality."""
    out = np.empty(faces.size)
    own = comp[faces]
    sizes = np.bincount(comp)
    n = centers.shape[0]
    for c in np.unique(own):
        at = np.flatnonzero(own == c)
        k = min(int(sizes[c]) + 1, n)
        count = max(1, min(samples, 2_000_000 // k, at.size))
        pick = faces[at[np.linspace(0, at.size - 1, count).round().astype(np.int64)]]
        d, j = tree.query(centers[pick], k=k)
        d, j = d.reshape(pick.size, k), j.reshape(pick.size, k)
        first = np.argmax(comp[j] != c, axis=1)
        reach_s = d[np.arange(pick.size), first]
        for lo in range(0, at.size, 1 << 16):
            block = faces[at[lo:lo + (1 << 16)]]
            gap = np.linalg.norm(centers[block][:, None] - centers[pick][None], axis=2)
            out[at[lo:lo + (1 << 16)]] = (gap + reach_s[None]).min(axis=1)
    # Room for the rounding of the sums: the bound must hold in floating point too.
    return out * (1 + 1e-9) + 1e-300


def _nearest_in_reach(centers, comp, n_comp, faces, reach, dist, idx):
    """For each of ``faces``, the nearest centroid of another component within its
    ``reach`` (an array, one per face; inclusive), written into ``dist`` / ``idx``
    (left inf / -1 if none).

    One tree per component, asked only by the faces of other components inside its
    bounding box grown by ``reach`` (found through a sort on x): every face is in one
    tree, and a face is asked about a component only when one may be in reach.
    """
    from scipy.spatial import cKDTree

    if not faces.size:
        return
    pts, own = centers[faces], comp[faces]
    reach = np.asarray(reach, np.float64)
    widest = float(reach.max())
    by_x = np.argsort(pts[:, 0], kind="stable")
    xs = pts[by_x, 0]
    members = np.argsort(comp, kind="stable")
    starts = np.searchsorted(comp[members], np.arange(n_comp + 1))
    best = np.full(faces.size, np.inf)
    best_j = np.full(faces.size, -1, np.int64)
    for c in range(n_comp):
        mine = members[starts[c]:starts[c + 1]]
        if not mine.size:
            continue
        lo, hi = centers[mine].min(axis=0), centers[mine].max(axis=0)
        span = by_x[np.searchsorted(xs, lo[0] - widest, "left"):
                    np.searchsorted(xs, hi[0] + widest, "right")]
        r = reach[span][:, None]
        inside = span[(own[span] != c)
                      & np.all((pts[span] >= lo - r) & (pts[span] <= hi + r), axis=1)]
        if not inside.size:
            continue
        # cKDTree's bound is strict; a reach is inclusive.
        bound = np.nextafter(float(reach[inside].max()), np.inf)
        d, j = cKDTree(centers[mine]).query(pts[inside], k=1, distance_upper_bound=bound)
        closer = np.isfinite(d) & (d <= reach[inside]) & (d < best[inside])
        best[inside[closer]] = d[closer]
        best_j[inside[closer]] = mine[j[closer]]
    hit = best_j >= 0
    dist[faces[hit]] = best[hit]
    idx[faces[hit]] = best_j[hit]


def similarity_matrix(adjacency: FaceAdjacency | FaceLinks, weights: ArrayLike, n_faces: int,
                      dtype: type = np.float64) -> sp.csr_matrix:
    """Symmetric sparse similarity matrix A with zero diagonal.

    Parameters
    ----------
    adjacency : FaceAdjacency or FaceLinks
    weights : (n_pairs,) float array
    n_faces : int
    dtype : the values' type (an integer type keeps integer weights exact in 4 bytes).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_faces, n_faces), of ``dtype`` (weights of
    repeated pairs add up).
    """
    p, q = adjacency.pairs[:, 0], adjacency.pairs[:, 1]
    # Indices made in the dtype scipy stores them in (int32 below 2^31 entries),
    # not int64 copies it narrows again: the same matrix at half the peak.
    index = np.int32 if max(2 * p.size, n_faces) < np.iinfo(np.int32).max else np.int64
    rows = np.concatenate([p, q], dtype=index)
    cols = np.concatenate([q, p], dtype=index)
    data: np.ndarray = np.concatenate([weights, weights], dtype=dtype)
    return sp.csr_matrix((data, (rows, cols)), shape=(n_faces, n_faces))
