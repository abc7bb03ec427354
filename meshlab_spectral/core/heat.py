"""Diffusion for a fixed time on a triangulated surface (numpy/scipy only).

A field averaged over a fixed geodesic radius is the solution of one implicit
heat step ``(M + t L) X = Q`` with the cotangent Laplacian ``L`` and the lumped
mass ``M`` (vertex areas), ``t = radius**2 / 2``: both discretise the same
continuous operator on every triangulation, so the average is a property of the
surface, not of its triangles. Used by the fixed-scale curvature
(:mod:`.surface_scale`) and the fixed-scale thickness (:mod:`.weights`).

On a mesh of more than :data:`EXACT_MAX_VERTICES` vertices the step is solved on
cells of a quarter of the radius instead (:func:`coarse_heat_step`): the sparse
LU of the full system grows faster than the mesh (2.4M faces: 237M non-zeros, a
minute), while the field is smooth at the radius, so a fixed number of cells per
radius holds it whatever the triangle count.

Units: lengths in mesh units.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from .chunks import ROWS_PER_BLOCK, by_rows

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats

__all__ = ["vertex_areas", "corner_cotangents", "cotangent_laplacian", "HeatOperator",
           "heat_step", "coarse_heat_step", "EXACT_MAX_VERTICES", "CELL_FRACTION"]

#: Up to this many vertices the heat step is solved exactly (sparse LU); above it on
#: cells (:func:`coarse_heat_step`). Every development model and its re-triangulations
#: (at most 89k vertices) is solved exactly.
EXACT_MAX_VERTICES = 200_000

#: The cells' side as a fraction of the averaging radius (:func:`coarse_heat_step`).
CELL_FRACTION = 0.25


def vertex_areas(vertices: ArrayLike, faces: ArrayLike, areas: ArrayLike | None = None) -> Floats:
    """Lumped mass: a third of the area of every face around each vertex, shape (n_vertices,)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if areas is None:
        areas = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                     axis=1)
    return np.asarray(np.bincount(f.ravel(), weights=np.repeat(np.asarray(areas) / 3.0, 3),
                                  minlength=v.shape[0]), np.float64)


def corner_cotangents(vertices: ArrayLike, faces: ArrayLike,
                      areas: ArrayLike | None = None) -> Floats:
    """The cotangent of every face's angle at each corner, clamped at 0.

    Negative cotangents (obtuse angles) are set to 0 so that one diffusion step never
    overshoots (every weight >= 0: a maximum principle); that changes the operator
    only on badly shaped triangles. Degenerate faces get 0.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    areas : (n_faces,) float array, optional, the faces' areas (twice the area is
        ``|u x w|`` at every corner: one value per face instead of three cross products).

    Returns
    -------
    (n_faces, 3) float64 array; column ``i`` is the angle at ``faces[:, i]``, opposite
    the edge ``(faces[:, i + 1], faces[:, i + 2])``.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    a = None if areas is None else np.asarray(areas, np.float64)

    def block(rows):
        # The three edge vectors of every face once (corner i to corner i + 1): the two
        # sides at a corner are one of them and another one negated, exactly the
        # differences v[b] - v[a] and v[c] - v[a] (negation is exact). A block of faces
        # at a time: the gathers stay small (2.4M faces: 331 -> 109 MiB at the peak, the
        # 55 MiB result included; tracemalloc).
        corner = [v[f[rows, i]] for i in range(3)]
        edge = [corner[(i + 1) % 3] - corner[i] for i in range(3)]
        twice = (np.linalg.norm(np.cross(edge[0], -edge[2]), axis=1) if a is None
                 else 2.0 * a[rows])
        cot = np.zeros((twice.shape[0], 3))
        fine = twice > 0
        for i in range(3):
            # cot = (u . w) / |u x w| at the corner between u and w (both leaving it).
            dot = -np.einsum("ij,ij->i", edge[i], edge[(i + 2) % 3])
            np.divide(dot, twice, out=cot[:, i], where=fine)
        return np.maximum(cot, 0.0, out=cot)

    return by_rows(block, f.shape[0])


def cotangent_laplacian(vertices: ArrayLike, faces: ArrayLike,
                        cotangents: ArrayLike | None = None) -> sp.csr_matrix:
    """The cotangent Laplacian ``L`` (positive semi-definite, rows sum to 0).

    ``L_ij = -(cot a_ij + cot b_ij) / 2`` for an edge ``ij`` with opposite
    angles ``a_ij, b_ij``, the cotangents of :func:`corner_cotangents` (obtuse
    angles count 0).

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    cotangents : (n_faces, 3) float array, optional, :func:`corner_cotangents`.

    Returns
    -------
    (n_vertices, n_vertices) csr_matrix, float64.
    """
    f = np.asarray(faces, np.int64)
    n, m = np.asarray(vertices).shape[0], f.shape[0]
    cot = corner_cotangents(vertices, f) if cotangents is None else np.asarray(cotangents)
    # The entries written in place, in index arrays of the matrix's own type, as
    # (b, c), (c, b) per corner (2.4M faces: 3.7 s -> 2.0 s against concatenated lists).
    index = np.int32 if n < np.iinfo(np.int32).max else np.int64
    rows, cols, vals = np.empty(6 * m, index), np.empty(6 * m, index), np.empty(6 * m)
    for i in range(3):
        b, c = f[:, (i + 1) % 3], f[:, (i + 2) % 3]
        there, back = slice(2 * i * m, (2 * i + 1) * m), slice((2 * i + 1) * m, (2 * i + 2) * m)
        rows[there], cols[there], rows[back], cols[back] = b, c, c, b
        vals[there] = vals[back] = 0.5 * cot[:, i]
    w = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    return (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()


class HeatOperator:
    """What every heat step on one mesh shares, computed once when first needed: the
    corner cotangents, the lumped mass and (for the exact step) the cotangent Laplacian.
    The curvature at one radius, the bend at another and the thickness all read it.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    areas : (n_faces,) float array, optional, the faces' areas.
    """

    def __init__(self, vertices: ArrayLike, faces: ArrayLike, areas: ArrayLike | None = None):
        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        self.areas = None if areas is None else np.asarray(areas, np.float64)

    @functools.cached_property
    def cotangents(self) -> Floats:
        """(n_faces, 3) float64, :func:`corner_cotangents`."""
        return corner_cotangents(self.vertices, self.faces, self.areas)

    @functools.cached_property
    def laplacian(self) -> sp.csr_matrix:
        """(n_vertices, n_vertices) csr_matrix, :func:`cotangent_laplacian`."""
        return cotangent_laplacian(self.vertices, self.faces, self.cotangents)

    @functools.cached_property
    def mass(self) -> Floats:
        """(n_vertices,) float64, :func:`vertex_areas`."""
        return vertex_areas(self.vertices, self.faces, self.areas)


def heat_step(vertices: ArrayLike, faces: ArrayLike, q: ArrayLike, radius: float, *,
              areas: ArrayLike | None = None, exact_max: int | None = None,
              operator: HeatOperator | None = None) -> Floats:
    """The density of integrated quantities ``q`` averaged over ``radius``: one implicit
    heat step ``(M + t L) X = Q``, ``t = radius**2 / 2`` (exact up to ``exact_max``
    vertices, else :func:`coarse_heat_step` on cells of :data:`CELL_FRACTION` of
    ``radius``).

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    q : (n_vertices, k) float array, each vertex's integral of the quantities (a
        density times :func:`vertex_areas`).
    radius : float > 0, mesh units.
    areas : (n_faces,) float array, optional.
    exact_max : int, meshes of up to this many vertices get the exact step (default
        :data:`EXACT_MAX_VERTICES`).
    operator : HeatOperator, optional, the mesh's, shared with other fields.

    Returns
    -------
    (n_vertices, k) float64 array, the smoothed densities (0 on unreferenced vertices).
    """
    from scipy.sparse.linalg import splu

    op = HeatOperator(vertices, faces, areas) if operator is None else operator
    v, f = op.vertices, op.faces
    if operator is not None and (v.shape[0] != np.shape(vertices)[0]
                                 or f.shape[0] != np.shape(faces)[0]):
        raise ValueError(f"the heat operator is of another mesh ({v.shape[0]} vertices, "
                         f"{f.shape[0]} faces; this one {np.shape(vertices)[0]} and "
                         f"{np.shape(faces)[0]})")
    mass = op.mass
    t = 0.5 * float(radius) ** 2
    if v.shape[0] <= (EXACT_MAX_VERTICES if exact_max is None else exact_max):
        # Unreferenced vertices have no mass: keep the system regular there.
        m = np.where(mass > 0, mass, 1.0)
        x = splu((sp.diags(m) + t * op.laplacian).tocsc()).solve(np.asarray(q, np.float64))
    else:
        x = coarse_heat_step(v, f, op.cotangents, q, mass, t, CELL_FRACTION * float(radius))
    x[mass <= 0] = 0.0
    return x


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
    # (Vertex ids as int32 where they fit: the three edge lists are most of the memory.)
    f = np.asarray(faces, np.int64)
    f = f.astype(np.int32) if n < np.iinfo(np.int32).max else f
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    del f
    inside = cube[a] == cube[b]
    a, b = a[inside], b[inside]
    del inside
    graph = sp.coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n, n))
    del a, b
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


def _conductances(v, faces, cotangents, cells, m, centre):
    """(m, m) csr_matrix: how well each pair of cells conducts, the summed dual edges of
    the mesh edges between them over the distance between their centroids."""
    # The conductance through each mesh edge that crosses between cells, from the faces'
    # corners (never the full Laplacian, which only the exact step needs): a corner of
    # cotangent c contributes c / 2 to the edge opposite it, times the edge's length.
    f = np.asarray(faces, np.int64)
    cot = np.asarray(cotangents, np.float64)
    # (Cell ids as int32 where they fit, and every temporary dropped once used: with the
    # others below, the bend field's step at 2.4M faces peaks about 280 MiB above its
    # inputs, not 722; tracemalloc.)
    ids = cells.astype(np.int32) if m < np.iinfo(np.int32).max else cells
    crossing = [(ids[f[:, (k + 1) % 3]] != ids[f[:, (k + 2) % 3]]) & (cot[:, k] > 0)
                for k in range(3)]
    total = sum(int(c.sum()) for c in crossing)
    rows, cols, vals = np.empty(total, ids.dtype), np.empty(total, ids.dtype), np.empty(total)
    at = 0
    for k, cross in enumerate(crossing):
        b, c = f[cross, (k + 1) % 3], f[cross, (k + 2) % 3]
        end = at + b.size
        rows[at:end], cols[at:end] = ids[b], ids[c]
        vals[at:end] = 0.5 * cot[cross, k] * np.linalg.norm(v[b] - v[c], axis=1)
        at = end
    del crossing, b, c
    # One direction per corner, then both: each cell pair's sum in either order.
    one_way = sp.csr_matrix((vals, (rows, cols)), shape=(m, m))
    del rows, cols, vals
    fc = (one_way + one_way.T).tocoo()
    del one_way
    gap = np.linalg.norm(centre[fc.row] - centre[fc.col], axis=1)
    conduct = sp.csr_matrix((fc.data / np.maximum(gap, 1e-300), (fc.row, fc.col)), shape=(m, m))
    del fc, gap
    return conduct


def coarse_heat_step(vertices: ArrayLike, faces: ArrayLike, cotangents: ArrayLike,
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
    cotangents : (n_faces, 3) float array, :func:`corner_cotangents`.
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
    conduct = _conductances(v, faces, cotangents, cells, m, centre)
    coarse_lap = sp.diags(np.asarray(conduct.sum(axis=1)).ravel()) - conduct
    system = (sp.diags(np.where(cell_mass > 0, cell_mass, 1.0)) + t * coarse_lap).tocsr()
    del coarse_lap
    qc = np.stack([np.bincount(cells, weights=q[:, k], minlength=m)
                   for k in range(q.shape[1])], axis=1)
    # The cells renumbered along the surface (reverse Cuthill-McKee) for the solve: the
    # matrix products then read neighbouring cells from nearby memory (2.4M faces, the
    # bend field's 474k cells: 4.6 -> 3.9 s, 6.8 -> 4.3 s on a busy machine; the grid's
    # components come numbered in vertex order, which subdivision and scans scatter).
    along = reverse_cuthill_mckee(system, symmetric_mode=True)
    xc = np.empty_like(qc)
    system = system[along][:, along]
    xc[along] = _jacobi_cg(system, qc[along])
    del system, qc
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

    # (Each vertex row has one entry per nearby cell, about ten: a quarter of the usual
    # block keeps the gathers small.)
    return by_rows(smooth, v.shape[0], ROWS_PER_BLOCK // 4)
