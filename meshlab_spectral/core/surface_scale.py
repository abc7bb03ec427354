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
   geodesic neighbourhood of radius about ``sqrt(2 t)``, whatever the mesh
   (:func:`.heat.heat_step`; on cells of a quarter of the radius above
   :data:`.heat.EXACT_MAX_VERTICES` vertices).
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
from .chunks import by_rows
from .heat import HeatOperator, heat_step
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats

__all__ = ["CurvatureField", "edge_curvature_tensors", "surface_curvature"]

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
        nrm = np.asarray(nrm, np.float64)
        both = by_rows(lambda rows: np.stack(_tangent_eigenvalues(
            (x[f[rows, 0]] + x[f[rows, 1]] + x[f[rows, 2]]) / 3, nrm[rows]), axis=1), f.shape[0])
        return np.ascontiguousarray(both[:, 0]), np.ascontiguousarray(both[:, 1])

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

        def block(rows):
            # A block of edges at a time (3.6M edges at 2.4M faces: the (n, 6) gathers
            # peaked 469 MiB).
            d = v[e[rows, 1]] - v[e[rows, 0]]
            d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
            x = 0.5 * (self.vertex_tensor[e[rows, 0]] + self.vertex_tensor[e[rows, 1]])
            quad = (x[:, 0] * d[:, 0] ** 2 + x[:, 1] * d[:, 1] ** 2 + x[:, 2] * d[:, 2] ** 2
                    + 2 * (x[:, 3] * d[:, 0] * d[:, 1] + x[:, 4] * d[:, 0] * d[:, 2]
                           + x[:, 5] * d[:, 1] * d[:, 2]))
            return quad * np.sqrt(2.0) * self.radius

        return by_rows(block, e.shape[0])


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
                      exact_max: int | None = None,
                      operator: HeatOperator | None = None) -> CurvatureField:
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
        larger ones :func:`.heat.coarse_heat_step` on cells of
        :data:`.heat.CELL_FRACTION` of ``radius`` (default :data:`.heat.EXACT_MAX_VERTICES`).
    operator : :class:`.heat.HeatOperator`, optional, the mesh's, when the caller
        shares it with other fields.

    Returns
    -------
    CurvatureField
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    q = edge_curvature_tensors(v, edges, angles, v.shape[0])
    x = heat_step(v, f, q, radius, areas=areas, exact_max=exact_max, operator=operator)
    return CurvatureField(vertex_tensor=x, radius=float(radius), vertices=v, faces=f,
                          normals=None if normals is None else np.asarray(normals, np.float64))
