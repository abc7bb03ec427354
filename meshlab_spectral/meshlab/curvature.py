"""Per-vertex principal curvatures from pymeshlab's curvature filters, on a private copy.

The filters overwrite vertex colours, normalise normals and drop
unreferenced vertices, so they run on a compact copy of the caller's arrays
and the values are returned in the caller's vertex order.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..core.mesh_checks import check_arrays
from ..errors import MeshError, ParameterError
from .io import _exceptions, _pymeshlab

__all__ = ["CURVATURE_METHODS", "DEFAULT_CURVATURE_METHOD", "principal_curvatures"]

#: pymeshlab's principal-curvature methods plus "Discrete" (Meyer et al.'s
#: mean/Gaussian curvature filter, k = H +- sqrt(H^2 - K)).
CURVATURE_METHODS = (
    "Quadric Fitting",
    "Taubin approximation",
    "Normal Cycles",
    "Scale Dependent Quadric Fitting",
    "Principal Component Analysis",
    "Discrete",
)


#: Chosen by measurement (README "Curvature"): accurate on analytic shapes,
#: one filter run for both curvatures, and it ran on all 190 PSB development
#: meshes, while "Quadric Fitting" aborts the whole process (double free
#: inside pymeshlab) on two of them (302, 327).
DEFAULT_CURVATURE_METHOD = "Discrete"


def _curvature_copy(vertices, faces):
    """Compact copy with only referenced vertices (the filters drop the others)."""
    used, inverse = np.unique(faces, return_inverse=True)
    return used, vertices[used], inverse.reshape(faces.shape).astype(np.int32)


def principal_curvatures(vertices, faces, method=DEFAULT_CURVATURE_METHOD, name="input",
                         repair=False):
    """Per-vertex principal curvatures from pymeshlab, on a private copy.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    method : str, one of :data:`CURVATURE_METHODS`.
    name : str, for messages.
    repair : bool
        On non-manifold edges, compute the curvature on a copy repaired with
        ``meshing_repair_non_manifold_edges(method='Split Vertices')`` and map
        it back by vertex position (the caller's faces are not changed).

    Returns
    -------
    k1, k2 : (n_vertices,) float64 arrays, ``k1 >= k2`` (1 / length),
        0 on unreferenced vertices; pymeshlab's sign (mean curvature > 0 on a
        convex sphere with outward normals).
    """
    if method not in CURVATURE_METHODS:
        raise ParameterError(f"unknown curvature method {method!r}; choose one of "
                             f"{list(CURVATURE_METHODS)}")
    if method == "Principal Component Analysis":
        warnings.warn("'Principal Component Analysis' returns covariance eigenvalues that grow "
                      "with mesh density, not curvatures", stacklevel=2)
    pm = _pymeshlab()
    v, f = check_arrays(vertices, faces, name)
    used, cv, cf = _curvature_copy(v, f)
    ms = pm.MeshSet()
    ms.add_mesh(pm.Mesh(vertex_matrix=cv, face_matrix=cf))
    if repair:
        ms.meshing_repair_non_manifold_edges(method="Split Vertices")
        # The repair leaves unreferenced vertices, on which the curvature filter
        # segfaults with autoclean=False: rebuild a compact copy.
        rm = ms.current_mesh()
        rm.compact()
        _, rv, rf = _curvature_copy(rm.vertex_matrix(), rm.face_matrix())
        ms = pm.MeshSet()
        ms.add_mesh(pm.Mesh(vertex_matrix=rv, face_matrix=rf))
    try:
        if method == "Discrete":
            ms.compute_scalar_by_discrete_curvature_per_vertex(curvaturetype="Mean Curvature")
            m = ms.current_mesh()
            h = m.vertex_custom_scalar_attribute_array("KH")
            g = m.vertex_custom_scalar_attribute_array("KG")
            root = np.sqrt(np.maximum(h * h - g, 0.0))
            ka, kb = h + root, h - root
        else:
            vals = []
            for which in ("Min Curvature", "Max Curvature"):
                ms.compute_curvature_principal_directions_per_vertex(
                    method=method, curvcolormethod=which, autoclean=False)
                vals.append(ms.current_mesh().vertex_scalar_array().copy())
            ka, kb = vals
    except _exceptions() as exc:
        msg = str(exc).strip().replace("\n", " ")
        hint = ""
        if "manifold" in msg:
            hint = "; pass repair=True to compute curvature on a repaired copy"
        raise MeshError(f"mesh {name}: pymeshlab curvature filter failed: {msg}{hint}") from None
    mv = ms.current_mesh().vertex_matrix()
    if mv.shape[0] != cv.shape[0] or (not repair and not np.array_equal(mv, cv)):
        # Vertices were renumbered (repair, or a filter's clean-up): map by position.
        ka, kb = _map_by_position(cv, mv, ka, kb, name)
    k1 = np.zeros(v.shape[0])
    k2 = np.zeros(v.shape[0])
    k1[used] = np.maximum(ka, kb)
    k2[used] = np.minimum(ka, kb)
    bad = ~(np.isfinite(k1) & np.isfinite(k2))
    if bad.any():
        k1[bad] = 0.0
        k2[bad] = 0.0
    return k1, k2


def _map_by_position(target, source, ka, kb, name):
    """Values of ``source`` vertices moved onto ``target`` vertices at the same position."""
    keys_s = np.ascontiguousarray(source).view([("x", "f8"), ("y", "f8"), ("z", "f8")]).ravel()
    keys_t = np.ascontiguousarray(target).view([("x", "f8"), ("y", "f8"), ("z", "f8")]).ravel()
    order = np.argsort(keys_s, kind="stable")
    pos = np.searchsorted(keys_s[order], keys_t)
    pos = np.clip(pos, 0, order.size - 1)
    hit = keys_s[order][pos] == keys_t
    if not hit.all():
        raise MeshError(f"mesh {name}: the curvature filter moved {int((~hit).sum())} vertices; "
                        "cannot map curvatures back")
    idx = order[pos]
    return ka[idx], kb[idx]

