"""Per-vertex principal curvatures from pymeshlab's curvature filters, on a private copy.

The filters overwrite vertex colours, normalise normals and drop
unreferenced vertices, so they run on a compact copy of the caller's arrays
and the values are returned in the caller's vertex order.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..core.chunks import compact_ids, slab_ids
from ..errors import MeshError
from .curvature_methods import (CURVATURE_METHODS, DEFAULT_CURVATURE_METHOD,
                                resolve_curvature_method)

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats

__all__ = ["CURVATURE_METHODS", "DEFAULT_CURVATURE_METHOD", "ISOLATED_METHODS", "principal_curvatures",
           "resolve_curvature_method", "shape_diameter"]

#: Methods that can end the whole process inside pymeshlab: "Quadric
#: Fitting" aborts with a double free on PSB models 302 and 327, and "Scale
#: Dependent Quadric Fitting" aborts or loops forever (ignoring Ctrl-C) on
#: components of a few triangles. They run in a child process, so a crash
#: there is an error here, not the end of the caller's program.
ISOLATED_METHODS = ("Quadric Fitting", "Scale Dependent Quadric Fitting")

#: Scale Dependent Quadric Fitting only sees components with at least this many
#: faces (a 4-face tetrahedron made it loop forever, an 8-face octahedron abort,
#: alone or beside a larger mesh); smaller ones get zero curvature.
SDQF_MIN_COMPONENT_FACES = 50

#: Above this many faces the discrete curvature is computed a piece of about this many
#: faces at a time (:func:`_discrete_in_pieces`): pymeshlab's copy of a 10M-face mesh
#: is 1.5 GB, a piece's a tenth of it.
PIECE_FACES = 1_000_000


def _curvature_copy(vertices, faces):
    """Compact copy with only referenced vertices (the filters drop the others).

    A count per vertex, not ``np.unique(faces, return_inverse=True)``: the same
    numbering (referenced vertices in their order) without sorting every corner
    (1.4 s at 2.4M faces), and no copy when every vertex is used (the working copy).
    """
    f = np.asarray(faces)
    used = np.flatnonzero(np.bincount(f.ravel(), minlength=vertices.shape[0]))
    if used.size == vertices.shape[0]:
        return used, vertices, f.astype(np.int32, copy=False)
    return used, vertices[used], compact_ids(f.ravel(), vertices.shape[0]).reshape(
        f.shape).astype(np.int32)


def _unit_scale(vertices):
    """A power of two bringing the largest coordinate into [0.5, 1).

    pymeshlab's curvature filters have absolute thresholds: on a unit sphere
    scaled below ~1e-9 or above ~1e30 the discrete filter returns 0 everywhere,
    and coordinates near 1e306 abort the process. Scaling by a power of two
    is exact, so meshes already of ordinary size get bit-identical values.
    """
    top = float(np.abs(vertices).max()) if vertices.size else 0.0
    if top == 0.0:
        return 1.0
    return float(np.ldexp(1.0, -int(np.frexp(top)[1])))


def principal_curvatures(vertices: ArrayLike, faces: ArrayLike,
                         method: str = DEFAULT_CURVATURE_METHOD, name: str = "input",
                         repair: bool = False,
                         isolate: bool | None = None) -> tuple[Floats, Floats]:
    """Per-vertex principal curvatures from pymeshlab, on a private copy.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    method : str, one of :data:`CURVATURE_METHODS` or a short name
        (:func:`resolve_curvature_method`).
    name : str, for messages.
    repair : bool
        Compute the curvature on a copy split at non-manifold edges and
        vertices (``meshing_repair_non_manifold_edges(method='Split Vertices')``,
        ``meshing_repair_non_manifold_vertices``) and map it back by vertex
        position (the caller's faces are not changed). Done anyway, after a
        first attempt, when pymeshlab refuses the mesh as non-manifold.
    isolate : bool, optional
        Run the filter in a child process; default: for
        :data:`ISOLATED_METHODS` only.

    Returns
    -------
    k1, k2 : (n_vertices,) float64 arrays, ``k1 >= k2`` (1 / length),
        0 on unreferenced vertices; pymeshlab's sign (mean curvature > 0 on a
        convex sphere with outward normals).
    """
    from ..core.mesh_checks import check_arrays

    method = resolve_curvature_method(method)
    if method == "Principal Component Analysis":
        warnings.warn("'Principal Component Analysis' returns covariance eigenvalues that grow "
                      "with mesh density, not curvatures", stacklevel=2)
    v, f = check_arrays(vertices, faces, name)
    if method == "Scale Dependent Quadric Fitting":
        f = _without_small_components(f, SDQF_MIN_COMPONENT_FACES, name)
    used, cv, cf = _curvature_copy(v, f)
    scale = _unit_scale(cv)
    # The scaled vertices are made inside the filter's call and dropped once pymeshlab
    # has its own copy (24 bytes per vertex less while the filter runs).
    args = (cv, scale, cf, method, repair, name)
    if isolate is None:
        isolate = method in ISOLATED_METHODS
    run = (lambda a: _isolated(a, method, name)) if isolate else (lambda a: _filter_values(*a))
    pieces = None
    if method == "Discrete" and not repair and not isolate and cf.shape[0] > PIECE_FACES:
        pieces = _discrete_in_pieces(cv, scale, cf, name)
    if pieces is not None:
        ka, kb = pieces
        mv = None
    else:
        try:
            ka, kb, mv = run(args)
        except MeshError as exc:
            if repair or "manifold" not in str(exc):
                raise
            # Non-manifold vertices (faces meeting at a point only) are refused too:
            # compute on a copy split there.
            repair = True
            args = args[:4] + (True, name)
            ka, kb, mv = run(args)
    if mv is not None:
        scaled = cv * scale  # again, now that the filter is done (not kept alive through it)
        if mv.shape[0] != cv.shape[0] or (not repair and not np.array_equal(mv, scaled)):
            # Vertices were renumbered (repair, or a filter's clean-up): map by position.
            ka, kb = _map_by_position(scaled, mv, ka, kb, name)
    k1 = np.zeros(v.shape[0])
    k2 = np.zeros(v.shape[0])
    k1[used] = np.maximum(ka, kb) * scale
    k2[used] = np.minimum(ka, kb) * scale
    bad = ~(np.isfinite(k1) & np.isfinite(k2))
    if bad.any():
        k1[bad] = 0.0
        k2[bad] = 0.0
    return k1, k2


def _discrete_in_pieces(cv, scale, cf, name):
    """The discrete filter's values on slabs of the mesh, one at a time: ``(ka, kb)`` in
    ``cv``'s order as :func:`_filter_values` gives them, or None when a piece is refused
    or renumbered (then the whole mesh goes through the filter as before).

    Meyer et al.'s mean and Gaussian curvature of a vertex read only the faces around
    it, and the filter visits faces in their order: a piece holding every face that
    touches its slab's vertices, in the mesh's order, gives those vertices the whole
    mesh's values bit for bit, and pymeshlab holds a tenth of the mesh at a time
    instead of all of it (1.5 GB at 10M faces). Vertices in the faces that cross into
    the piece are read from their own slab's piece. A non-manifold edge, which the filter
    refuses, is whole in the piece of either end, so a mesh refused whole is refused
    in pieces too.
    """
    n_pieces = -(-cf.shape[0] // PIECE_FACES)
    slab = slab_ids(cv, n_pieces)
    corner_slabs = slab[cf]
    lo, hi = corner_slabs.min(axis=1), corner_slabs.max(axis=1)
    del corner_slabs
    ka = np.zeros(cv.shape[0])
    kb = np.zeros(cv.shape[0])
    local = np.empty(cv.shape[0], np.int32)
    for piece in range(n_pieces):
        # Slabs are consecutive along one axis: a face touching this slab has it
        # between its lowest and highest corner slab.
        pf = cf[(lo <= piece) & (hi >= piece)]
        if pf.shape[0] == 0:
            # A slab without vertices (many share one coordinate, so the slab before it
            # took them all): nothing to compute, and pymeshlab refuses an empty mesh.
            continue
        pv = np.flatnonzero(np.bincount(pf.ravel(), minlength=cv.shape[0]))
        local[pv] = np.arange(pv.size, dtype=np.int32)
        piece_vertices = cv[pv]
        try:
            a, b, mv = _filter_values(piece_vertices, scale, local[pf], "Discrete", False, name)
        except MeshError:
            return None
        if mv.shape[0] != pv.size or not np.array_equal(mv, piece_vertices * scale):
            return None
        own = slab[pv] == piece
        ka[pv[own]] = a[own]
        kb[pv[own]] = b[own]
    return ka, kb


def _without_small_components(faces, min_faces, name):
    from scipy.sparse.csgraph import connected_components

    from ..core.dual_graph import face_adjacency, similarity_matrix

    adj = face_adjacency(faces)
    a = similarity_matrix(adj, np.ones(adj.pairs.shape[0]), faces.shape[0])
    _, comp = connected_components(a, directed=False)
    big = np.bincount(comp)[comp] >= min_faces
    if not big.any():
        raise MeshError(f"mesh {name}: every component has fewer than {min_faces} faces; "
                        "'Scale Dependent Quadric Fitting' loops forever or aborts on such "
                        f"small pieces (use the default {DEFAULT_CURVATURE_METHOD!r})")
    return faces[big]


def _isolated(args, method, name):
    """:func:`_filter_values` in a child process (see :data:`ISOLATED_METHODS`)."""
    from ..isolation.pool import run_tasks

    res = run_tasks(_filter_values, [("curvature", args, {})], jobs=1)[0]
    if res.ok:
        return res.value
    if res.error.startswith("MeshError: "):
        raise MeshError(res.error[len("MeshError: "):].split("\n")[0])
    raise MeshError(f"mesh {name}: pymeshlab's curvature filter {method!r} crashed ({res.error}); "
                    "it ran in a separate process, so this one is unaffected; the default "
                    f"method {DEFAULT_CURVATURE_METHOD!r} does not have this problem")


def _filter_meshset(cv, scale, cf, repair):
    """A MeshSet holding the compact copy, its vertices times ``scale``; with ``repair``
    split at non-manifold edges and vertices (the filters refuse those)."""
    from .io import _pymeshlab

    pm = _pymeshlab()
    ms = pm.MeshSet()
    ms.add_mesh(pm.Mesh(vertex_matrix=cv * scale, face_matrix=cf))
    if repair:
        ms.meshing_repair_non_manifold_edges(method="Split Vertices")
        if ms.get_topological_measures()["non_two_manifold_edges"]:
            # Splitting does not separate two sheets that share an edge: drop the
            # faces there (from this curvature copy only; vertices left without a
            # face get zero curvature, every face is still segmented).
            ms.meshing_repair_non_manifold_edges(method="Remove Faces")
        ms.meshing_repair_non_manifold_vertices(vertdispratio=0)
        # The repair leaves unreferenced vertices, on which the curvature filter
        # segfaults with autoclean=False: rebuild a compact copy.
        rm = ms.current_mesh()
        rm.compact()
        _, rv, rf = _curvature_copy(rm.vertex_matrix(), rm.face_matrix())
        ms = pm.MeshSet()
        ms.add_mesh(pm.Mesh(vertex_matrix=rv, face_matrix=rf))
    return ms


def _filter_values(cv, scale, cf, method, repair, name):
    """Run the pymeshlab filter on a compact copy, its vertices times ``scale``: (ka, kb,
    vertex matrix it ended with)."""
    from .io import _exceptions

    ms = _filter_meshset(cv, scale, cf, repair)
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
        raise MeshError(f"mesh {name}: pymeshlab curvature filter failed: {msg}") from None
    return ka, kb, ms.current_mesh().vertex_matrix()


def _map_by_position(target, source, ka, kb, name):
    """Values of ``source`` vertices moved onto ``target`` vertices at the same position
    (0 where the repaired copy has no vertex there any more)."""
    keys_s = np.ascontiguousarray(source).view([("x", "f8"), ("y", "f8"), ("z", "f8")]).ravel()
    keys_t = np.ascontiguousarray(target).view([("x", "f8"), ("y", "f8"), ("z", "f8")]).ravel()
    order = np.argsort(keys_s, kind="stable")
    pos = np.searchsorted(keys_s[order], keys_t)
    pos = np.clip(pos, 0, order.size - 1)
    hit = keys_s[order][pos] == keys_t
    if hit.mean() < 0.99:
        raise MeshError(f"mesh {name}: the curvature filter moved {int((~hit).sum())} vertices; "
                        "cannot map curvatures back")
    idx = order[pos]
    return np.where(hit, ka[idx], 0.0), np.where(hit, kb[idx], 0.0)


#: Above this many faces the shape diameter is measured on a vertex-clustered copy
#: (cells of a quarter of the averaging radius) and read at each vertex from the
#: copy's nearest vertex: the rays cost grows with the vertices (2.4M faces: 48 s on
#: the mesh, 9 s through the copy, the diameters within 2.4 % (median),
#: benchmarks/shape_diameter_speed.py), while the factor reads the diameter averaged
#: over the radius only. Every development model is below it.
SDF_EXACT_MAX_FACES = 200_000


def shape_diameter(vertices: ArrayLike, faces: ArrayLike, name: str = "input",
                   repair: bool = False, rays: int = 64, cell: float | None = None,
                   exact_max: int = SDF_EXACT_MAX_FACES) -> Floats:
    """Per-vertex shape diameter (the thickness of the solid under the surface) from
    pymeshlab's ``compute_scalar_by_shape_diameter_function_per_vertex`` (rays in a
    cone around the inward normal), on a private copy as :func:`principal_curvatures`.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array, consistently oriented.
    name : str, for messages.
    repair : bool, on a copy split at non-manifold edges and vertices (done anyway
        when pymeshlab refuses the mesh as non-manifold).
    rays : int, rays per vertex.
    cell : float, optional, the clustering cell (mesh units) of the copy measured
        instead above ``exact_max`` faces; None: always the mesh itself.
    exact_max : int

    Returns
    -------
    (n_vertices,) float64 array (length); NaN where no ray found the other side and
    on unreferenced vertices.
    """
    from ..core.mesh_checks import check_arrays
    from .io import _exceptions

    v, f = check_arrays(vertices, faces, name)
    used, cv, cf = _curvature_copy(v, f)
    scale = _unit_scale(cv)
    proxy = cell is not None and cf.shape[0] > exact_max
    side = float(cell) * scale if cell is not None else 0.0
    for attempt in (repair, True):
        try:
            ms = _filter_meshset(cv, scale, cf, attempt)
            if proxy:
                from .io import _pymeshlab

                ms.meshing_decimation_clustering(
                    threshold=_pymeshlab().PureValue(side))
            ms.compute_scalar_by_shape_diameter_function_per_vertex(rays=int(rays))
            break
        except _exceptions() as exc:
            msg = str(exc).strip().replace("\n", " ")
            if attempt or "manifold" not in msg:
                raise MeshError(f"mesh {name}: pymeshlab shape diameter filter failed: "
                                f"{msg}") from None
    m = ms.current_mesh()
    values, mv = m.vertex_scalar_array().copy(), m.vertex_matrix()
    scaled = cv * scale
    if proxy:
        from scipy.spatial import cKDTree

        values = values[cKDTree(mv).query(scaled)[1]]
    elif mv.shape[0] != cv.shape[0] or not np.array_equal(mv, scaled):
        values = _map_by_position(scaled, mv, values, values, name)[0]
    out = np.full(v.shape[0], np.nan)
    out[used] = values / scale
    return out
