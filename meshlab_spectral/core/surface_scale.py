"""Stage 1a: curvature as a property of the surface at a fixed scale (numpy/scipy only).

Per-vertex curvature from a one-ring estimator measures the triangles as much
as the shape: on a finely meshed region it sees finger- and face-scale detail,
on a coarse one it does not, and on a region subdivided in place (new vertices
on the old flat triangles) it reads the new vertices as flat and the old edges
as sharp folds. Here the curvature is measured so that it does not depend on
how the surface is triangulated:

1. **Normal-cycle tensor** (Cohen-Steiner & Morvan 2003): every manifold edge
   ``e`` contributes ``beta_e |e| e e^T`` (``beta_e`` its signed dihedral
   angle, positive on convex edges; ``e`` its unit direction), half to each
   end vertex. This is an *integral* of the curvature over the surface: a
   flat triangle subdivided into smaller ones adds edges with ``beta = 0`` and
   leaves every sum unchanged, and a crease spread over ten small edges sums to
   the same as one sharp edge.
2. **Diffusion for a fixed time**: the integrated tensors are turned into a
   density and smoothed by one implicit heat step ``(M + t L) X = Q`` with the
   cotangent Laplacian ``L`` and the lumped mass ``M`` (vertex areas). Both are
   discretisations of the same continuous operator on every triangulation, so
   the result is the curvature density of the surface averaged over a
   geodesic neighbourhood of radius about ``sqrt(2 t)``, whatever the mesh.
   On a mesh of more than :data:`EXACT_MAX_VERTICES` vertices the step is
   solved on cells of a quarter of the radius instead (:func:`coarse_heat_step`):
   the sparse LU of the full system grows faster than the mesh (2.4M faces:
   237M non-zeros, a minute), while the field is smooth at the radius, so a
   fixed number of cells per radius holds it whatever the triangle count.
3. The smoothed density's two tangent eigenvalues are the principal
   curvatures (its eigenvectors are the principal directions turned by 90
   degrees); the normal curvature across an edge ``e`` is ``e^T X e``.

Units: lengths in mesh units, curvatures in 1 / length, ``radius`` in mesh
units (the caller turns a fraction of ``sqrt(area)`` into it).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from .chunks import by_rows
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats

__all__ = ["CurvatureField", "cotangent_laplacian", "vertex_areas", "edge_curvature_tensors",
           "surface_curvature", "coarse_heat_step", "EXACT_MAX_VERTICES"]

#: Up to this many vertices the heat step is solved exactly (sparse LU); above it on
#: cells (:func:`coarse_heat_step`). Every development model and its re-triangulations
#: (at most 89k vertices) is solved exactly.
EXACT_MAX_VERTICES = 200_000

#: Components of a symmetric 3x3 tensor stored as 6 columns: xx, yy, zz, xy, xz, yz.
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


@dataclass(frozen=True, repr=False)
class CurvatureField(ShortRepr):
    """Curvature of the surface at a fixed scale.

    Attributes
    ----------
    vertex_tensor : (n_vertices, 6) float64 array, the smoothed normal-cycle
        density (1 / length) per vertex, symmetric 3x3 tensors as
        ``xx, yy, zz, xy, xz, yz``.
    radius : float, the smoothing radius ``sqrt(2 t)`` in mesh units.
    vertices, faces : the mesh (float (n_vertices, 3), int (n_faces, 3)) and
        ``normals``, (n_faces, 3) unit normals or None (the faces' own): what
        :attr:`k1` and :attr:`k2` are read on.
    k1, k2 : (n_faces,) float64 arrays, principal curvatures per face
        (``k1 >= k2``, positive on a convex cap with outward normals); computed
        when first read (the bend field never reads them: 1 s at 2.4M faces).
    """

    vertex_tensor: np.ndarray
    radius: float
    vertices: np.ndarray = dataclasses.field(repr=False)
    faces: np.ndarray = dataclasses.field(repr=False)
    normals: np.ndarray | None = dataclasses.field(default=None, repr=False)

    @functools.cached_property
    def _principal(self):
        f = self.faces
        nrm = self.normals
        if nrm is None:
            v = self.vertices
            nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
            nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        x = self.vertex_tensor  # the mean of the corners, without an (n_faces, 3, 6) copy
        return _tangent_eigenvalues((x[f[:, 0]] + x[f[:, 1]] + x[f[:, 2]]) / 3,
                                    np.asarray(nrm, np.float64))

    @property
    def k1(self) -> Floats:
        return self._principal[0]

    @property
    def k2(self) -> Floats:
        return self._principal[1]

    def bend(self, vertices: ArrayLike, edges: ArrayLike) -> Floats:
        """How much the surface bends across each edge over the field's width.

        ``e^T X e`` (the normal curvature perpendicular to the edge, from the
        mean of the two end vertices' smoothed tensors) times ``2 sqrt(t) =
        sqrt(2) * radius``: for one isolated crease of exterior angle theta this
        is about theta at the crease, for a smooth bend the angle the normal
        turns through over that width. Radians; positive convex, negative concave.

        Parameters
        ----------
        vertices : (n_vertices, 3) float array
        edges : (n, 2) int array of vertex indices.

        Returns
        -------
        (n,) float64 array.
        """
        v = np.asarray(vertices, np.float64)
        e = np.asarray(edges, np.int64)
        if e.size == 0:
            return np.zeros(0)
        d = v[e[:, 1]] - v[e[:, 0]]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        x = 0.5 * (self.vertex_tensor[e[:, 0]] + self.vertex_tensor[e[:, 1]])
        quad = (x[:, 0] * d[:, 0] ** 2 + x[:, 1] * d[:, 1] ** 2 + x[:, 2] * d[:, 2] ** 2
                + 2 * (x[:, 3] * d[:, 0] * d[:, 1] + x[:, 4] * d[:, 0] * d[:, 2]
                       + x[:, 5] * d[:, 1] * d[:, 2]))
        return quad * np.sqrt(2.0) * self.radius


def vertex_areas(vertices: ArrayLike, faces: ArrayLike, areas: ArrayLike | None = None) -> Floats:
    """Lumped mass: a third of the area of every face around each vertex, shape (n_vertices,)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if areas is None:
        areas = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                     axis=1)
    return np.asarray(np.bincount(f.ravel(), weights=np.repeat(np.asarray(areas) / 3.0, 3),
                                  minlength=v.shape[0]), np.float64)


def cotangent_laplacian(vertices: ArrayLike, faces: ArrayLike) -> sp.csr_matrix:
    """The cotangent Laplacian ``L`` (positive semi-definite, rows sum to 0).

    ``L_ij = -(cot a_ij + cot b_ij) / 2`` for an edge ``ij`` with opposite
    angles ``a_ij, b_ij``. Negative cotangents (obtuse angles) are set to 0 so
    that one diffusion step never overshoots (every weight >= 0: a maximum
    principle); that changes the operator only on badly shaped triangles.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array

    Returns
    -------
    (n_vertices, n_vertices) csr_matrix, float64.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n, m = v.shape[0], f.shape[0]
    # The three edge vectors of every face once (corner i to corner i + 1): the two
    # sides at a corner are one of them and another one negated, exactly the
    # differences v[b] - v[a] and v[c] - v[a] (negation is exact). The entries are
    # written in place, in index arrays of the matrix's own type, as (b, c), (c, b)
    # per corner: the same matrix, bit for bit, at half the time of gathering six
    # differences and concatenating lists (2.4M faces: 3.7 s -> 2.0 s).
    corner = [v[f[:, i]] for i in range(3)]
    edge = [corner[(i + 1) % 3] - corner[i] for i in range(3)]
    del corner
    index = np.int32 if n < np.iinfo(np.int32).max else np.int64
    rows, cols, vals = np.empty(6 * m, index), np.empty(6 * m, index), np.empty(6 * m)
    for i in range(3):
        # Angle at corner a = f[:, i], opposite the edge (b, c).
        u, w = edge[i], -edge[(i + 2) % 3]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = (u * w).sum(axis=1) / np.maximum(cross, 1e-300)
        cot = np.where(cross > 0, np.maximum(cot, 0.0), 0.0)
        b, c = f[:, (i + 1) % 3], f[:, (i + 2) % 3]
        there, back = slice(2 * i * m, (2 * i + 1) * m), slice((2 * i + 1) * m, (2 * i + 2) * m)
        rows[there], cols[there], rows[back], cols[back] = b, c, c, b
        vals[there] = vals[back] = 0.5 * cot
    w = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    return (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()


def edge_curvature_tensors(vertices: ArrayLike, edges: ArrayLike, angles: ArrayLike,
                           n_vertices: int) -> Floats:
    """Integrated normal-cycle tensor per vertex: half of ``beta |e| e e^T`` of every
    edge at each of its two ends.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    edges : (n_edges, 2) int array, the manifold edges.
    angles : (n_edges,) float array, signed exterior dihedral angle (radians,
        positive convex).
    n_vertices : int

    Returns
    -------
    (n_vertices, 6) float64 array (length: the tensor integrated over the
    vertex's share of the surface).
    """
    v = np.asarray(vertices, np.float64)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    beta = np.asarray(angles, np.float64)
    # Flat edges add exact zeros to every sum: leave them out (the concave field
    # has every convex edge at 0, about half of them).
    bent = beta != 0
    e, beta = e[bent], beta[bent]
    d = v[e[:, 1]] - v[e[:, 0]]
    length = np.linalg.norm(d, axis=1)
    d = d / np.maximum(length, 1e-300)[:, None]
    s = 0.5 * beta * length
    q = np.zeros((n_vertices, 6))
    for col, (i, j) in enumerate(_SYM):
        val = s * d[:, i] * d[:, j]
        q[:, col] = np.bincount(e[:, 0], weights=val, minlength=n_vertices) \
            + np.bincount(e[:, 1], weights=val, minlength=n_vertices)
    return q


def _tangent_eigenvalues(x, normals):
    """The two eigenvalues of symmetric tensors restricted to the planes
    orthogonal to ``normals``, largest first. x: (n, 6), normals: (n, 3) unit."""
    n = normals
    # An orthonormal tangent basis (u, w) per plane.
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = np.cross(n, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    w = np.cross(n, u)

    def form(p, q):
        return (x[:, 0] * p[:, 0] * q[:, 0] + x[:, 1] * p[:, 1] * q[:, 1]
                + x[:, 2] * p[:, 2] * q[:, 2]
                + x[:, 3] * (p[:, 0] * q[:, 1] + p[:, 1] * q[:, 0])
                + x[:, 4] * (p[:, 0] * q[:, 2] + p[:, 2] * q[:, 0])
                + x[:, 5] * (p[:, 1] * q[:, 2] + p[:, 2] * q[:, 1]))

    a, b, c = form(u, u), form(u, w), form(w, w)
    mid = 0.5 * (a + c)
    half = np.sqrt(0.25 * (a - c) ** 2 + b * b)
    return mid + half, mid - half


def surface_curvature(vertices: ArrayLike, faces: ArrayLike, edges: ArrayLike,
                      angles: ArrayLike, radius: float, *,
                      areas: ArrayLike | None = None, normals: ArrayLike | None = None,
                      exact_max: int = EXACT_MAX_VERTICES,
                      laplacian: sp.spmatrix | None = None) -> CurvatureField:
    """Principal curvatures of the surface averaged over a fixed geodesic radius.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array, consistently oriented (outward for closed parts).
    edges : (n_edges, 2) int array, the manifold edges (``FaceAdjacency.edges``).
    angles : (n_edges,) float array, their signed exterior dihedral angles
        (radians, positive convex: :func:`~.dual_graph.dihedral_angles`).
    radius : float > 0, smoothing radius in mesh units (diffusion time
        ``t = radius**2 / 2``).
    areas : (n_faces,) float array, optional.
    normals : (n_faces, 3) float array of unit normals, optional.
    exact_max : int, meshes of up to this many vertices get the exact heat step,
        larger ones :func:`coarse_heat_step` on cells of a quarter of ``radius``.
    laplacian : (n_vertices, n_vertices) sparse, optional, the mesh's
        :func:`cotangent_laplacian` when the caller has it already.

    Returns
    -------
    CurvatureField
    """
    from scipy.sparse.linalg import splu

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    nv = v.shape[0]
    q = edge_curvature_tensors(v, edges, angles, nv)
    mass = vertex_areas(v, f, areas)
    t = 0.5 * float(radius) ** 2
    # Unreferenced vertices have no mass: keep the system regular there.
    m = np.where(mass > 0, mass, 1.0)
    lap = cotangent_laplacian(v, f) if laplacian is None else laplacian
    if nv <= exact_max:
        x = splu((sp.diags(m) + t * lap).tocsc()).solve(q)
    else:
        x = coarse_heat_step(v, f, lap, q, mass, t, 0.25 * float(radius))
    x[mass <= 0] = 0.0
    return CurvatureField(vertex_tensor=x, radius=float(radius), vertices=v, faces=f,
                          normals=None if normals is None else np.asarray(normals, np.float64))


def _cells(vertices, faces, cell):
    """Cells of side ``cell``: the connected pieces of the mesh inside each cube of a
    grid of that side (the inside and the outside of a thin wall in one cube are two
    cells). Returns (n_vertices,) int64 cell ids 0..m-1 and m."""
    from scipy.sparse.csgraph import connected_components

    v = np.asarray(vertices, np.float64)
    n = v.shape[0]
    key = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    span = key.max(axis=0) + 1
    cube = np.unique((key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2],
                     return_inverse=True)[1].ravel()
    f = np.asarray(faces, np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    inside = cube[a] == cube[b]
    graph = sp.coo_matrix((np.ones(int(inside.sum()), np.int8), (a[inside], b[inside])),
                          shape=(n, n))
    m, cells = connected_components(graph, directed=False)
    return cells.astype(np.int64), int(m)


def _jacobi_cg(system, rhs, tol=1e-6, max_iter=1000):
    """Conjugate gradients with a Jacobi preconditioner, every column of ``rhs`` at
    once (each column its own scalars); for a well-conditioned SPD ``system``.

    ``tol``: relative residual per column (the cells' discretisation error is far
    larger). The iterates and the matrix are float32: the matrix products are most
    of the time and move half the bytes (2.4M faces: the bend field's 474k cells,
    7.0 s -> 4.7 s, the same labels as float64).
    A looser ``tol`` (1e-4: a third fewer steps) moved one cut of that mesh
    (1-RI 0.017), so it stays. Returns float64.

    Raises
    ------
    RuntimeError when ``max_iter`` steps do not reach ``tol`` (never seen: about
    90 steps on 2.4M faces; the system's condition number does not grow with
    the triangle count).
    """
    def dots(a, b):
        return np.einsum("ij,ij->j", a, b).astype(np.float64)

    a32 = sp.csr_matrix(system, dtype=np.float32)
    b = np.asarray(rhs, np.float32)
    d = a32.diagonal()[:, None]
    x = b / d
    r = b - a32 @ x
    z = r / d
    p = z.copy()
    step = np.empty_like(p)
    rz = dots(r, z)
    goal = (tol * tol) * np.maximum(dots(b, b), 1e-300)
    for _ in range(max_iter):
        if np.all(dots(r, r) <= goal):
            return x.astype(np.float64)
        ap = a32 @ p
        alpha = (rz / np.maximum(dots(p, ap), 1e-300)).astype(np.float32)
        x += np.multiply(p, alpha, out=step)
        r -= np.multiply(ap, alpha, out=step)
        np.divide(r, d, out=z)
        rz_next = dots(r, z)
        p *= (rz_next / np.maximum(rz, 1e-300)).astype(np.float32)
        p += z
        rz = rz_next
    raise RuntimeError(f"the cells' heat step did not converge in {max_iter} steps "
                       f"(relative residual {float(np.sqrt((dots(r, r) / goal).max())) * tol:.2g})")


def coarse_heat_step(vertices: ArrayLike, faces: ArrayLike, laplacian: sp.spmatrix,
                     q: ArrayLike, mass: ArrayLike, t: float, cell: float) -> Floats:
    """The heat step ``(M + t L) X = Q`` solved on cells of side ``cell``.

    The cells are :func:`_cells` (connected surface pieces of a grid's cubes). On
    them the step is the same equation discretised by finite volumes: a cell's mass
    and integrated tensor are the sums of its vertices', and two cells conduct
    through the length of the boundary between them (the dual edges of the mesh
    edges that cross it: ``-L_ij |e_ij|`` each) divided by the distance between
    their centroids. With ``cell`` a quarter of ``sqrt(2 t)`` that system's
    condition number does not grow with the triangle count, so Jacobi-preconditioned
    conjugate gradients solve it in a bounded number of steps (about 90 on 2.4M faces
    at 0.6 % of sqrt(area)). Each vertex then takes the
    mass-weighted Gaussian mean (width ``cell``) of its own cell's and the
    neighbouring cells' values.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    laplacian : (n_vertices, n_vertices) sparse, :func:`cotangent_laplacian`.
    q : (n_vertices, k) float array, integrated quantities (:func:`edge_curvature_tensors`).
    mass : (n_vertices,) float array, :func:`vertex_areas`.
    t : float, diffusion time (length^2).
    cell : float, cell side (length).

    Returns
    -------
    (n_vertices, k) float64 array, the smoothed density per vertex.
    """
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    v = np.asarray(vertices, np.float64)
    q = np.asarray(q, np.float64)
    mass = np.asarray(mass, np.float64)
    cells, m = _cells(v, faces, cell)
    cell_mass = np.bincount(cells, weights=mass, minlength=m)
    centre = np.stack([np.bincount(cells, weights=mass * v[:, k], minlength=m)
                       for k in range(3)], axis=1) / np.maximum(cell_mass, 1e-300)[:, None]
    lap = sp.coo_matrix(laplacian)
    cross = (lap.row != lap.col) & (cells[lap.row] != cells[lap.col])
    i, j = lap.row[cross], lap.col[cross]
    dual = -lap.data[cross] * np.linalg.norm(v[i] - v[j], axis=1)
    # Both directions of every mesh edge are entries: each cell pair gets its sum once.
    flux = sp.csr_matrix((dual, (cells[i], cells[j])), shape=(m, m))
    flux.sum_duplicates()
    fc = flux.tocoo()
    gap = np.linalg.norm(centre[fc.row] - centre[fc.col], axis=1)
    conduct = sp.csr_matrix((fc.data / np.maximum(gap, 1e-300), (fc.row, fc.col)), shape=(m, m))
    coarse_lap = sp.diags(np.asarray(conduct.sum(axis=1)).ravel()) - conduct
    system = (sp.diags(np.where(cell_mass > 0, cell_mass, 1.0)) + t * coarse_lap).tocsr()
    qc = np.stack([np.bincount(cells, weights=q[:, k], minlength=m)
                   for k in range(q.shape[1])], axis=1)
    # The cells renumbered along the surface (reverse Cuthill-McKee) for the solve: the
    # matrix products then read neighbouring cells from nearby memory (2.4M faces, the
    # bend field's 474k cells: 6.8 -> 4.3 s; the grid's components come numbered in
    # vertex order, which subdivision and scans scatter).
    along = reverse_cuthill_mckee(system, symmetric_mode=True)
    xc = np.empty_like(qc)
    xc[along] = _jacobi_cg(system[along][:, along], qc[along])
    near = (conduct + sp.identity(m, format="csr")).tocsr()
    near.sort_indices()

    def smooth(rows):
        # Gaussian-weighted mean over the vertex's cell and its neighbours.
        own = cells[rows]
        count = np.diff(near.indptr)[own]
        first = np.repeat(near.indptr[own], count)
        step = np.arange(first.size) - np.repeat(np.cumsum(count) - count, count)
        other = near.indices[first + step]
        vertex = np.repeat(np.arange(own.size), count)
        gap = v[rows][vertex] - centre[other]
        d2 = np.einsum("ij,ij->i", gap, gap)
        w = np.exp(-d2 / (cell * cell)) * cell_mass[other]
        # One row of Gaussian weights per vertex: the means are one sparse product.
        weights = sp.csr_matrix((w, other, np.append(0, np.cumsum(count))),
                                shape=(own.size, m))
        total = np.asarray(weights.sum(axis=1)).ravel()
        return (weights @ xc) / np.maximum(total, 1e-300)[:, None]

    return by_rows(smooth, v.shape[0])
