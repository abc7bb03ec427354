"""Ordinary mesh defects, handled on a private working copy (numpy/scipy only).

Meshes as users find them have duplicate vertices, unwelded seams,
zero-area and duplicate faces, inconsistently oriented faces, non-manifold
edges and specks. :func:`prepare_mesh` turns the input into a *working mesh*
the segmentation can use, and remembers how to give every input face a
label in the input's own order:

1. **Weld**: vertices at exactly the same position are merged (unwelded
   patches, triangle soups), then boundary vertices closer than
   ``weld_tolerance`` times the bounding-box diagonal (seams written with
   rounding noise).
2. **Degenerate faces** (zero area, or two corners at one vertex after
   welding) and **duplicate faces** (the same three vertices twice) leave the
   working mesh; each takes the label of the working face it shares most
   vertices with (or the nearest one).
3. **Orientation** (:mod:`.orientation`): faces are flipped so that each connected component is
   consistently oriented (a breadth-first walk over manifold edges); a
   closed component is then turned outward (positive signed volume), an open
   one keeps the orientation of most of its input area.
4. **Non-manifold edges** stay (the dual graph links every pair of faces
   around them); pymeshlab's curvature filter, where it runs, gets a copy split at
   them (:func:`~meshlab_spectral.meshlab.filter.segment_meshset`).
5. **Unreferenced vertices** are ignored.

Each step that changed something adds a sentence to ``notes``. Only a mesh
with nothing to segment (no faces, or no face with area) is an error.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import MeshError
from .chunks import equal_rows, index_dtype
from .dual_graph import face_adjacency
from .mesh_checks import check_arrays, unit_scale
from .orientation import orient_faces
from .shape_index import face_areas
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike

__all__ = ["PreparedMesh", "prepare_mesh", "WELD_TOLERANCE"]

#: Boundary vertices closer than this fraction of the bounding-box diagonal are welded.
WELD_TOLERANCE = 1e-7


@dataclass(repr=False)
class PreparedMesh(ShortRepr):
    """The working copy of a mesh and the way back to the input's faces.

    Attributes
    ----------
    vertices : (n_working_vertices, 3) float64 array, input units.
    faces : (n_working_faces, 3) int array (int32 below 2**31 vertices), consistently oriented.
    input_face : (n_working_faces,) int array (int32 below 2**31 faces), the input face
        of each working face.
    vertex_map : (n_input_vertices,) int array, working vertex of each input
        vertex (-1 for unreferenced ones).
    n_input_faces : int
    partner : (n_input_faces,) int array (int32 below 2**31 faces), for every input face the working
        face whose label it takes (itself for faces kept).
    flipped : (n_working_faces,) bool array, faces whose orientation was reversed.
    n_nonmanifold_edges : int
    adjacency : FaceAdjacency of the working faces.
    areas : (n_working_faces,) float64 array, areas of the working mesh scaled by ``scale``.
    scale : float, power of two bringing the largest coordinate into [0.5, 1)
        (:func:`~.mesh_checks.unit_scale`): the units the core computes in.
    defects : dict, what was found: ``welded``, ``degenerate``, ``duplicate``,
        ``flipped``, ``nonmanifold``, ``unorientable`` (counts; 0 = none).
    notes : list of str, what was found and done, one sentence each.
    n_components : int, connected components of the working faces across manifold
        edges (0: not known).
    """

    vertices: np.ndarray
    faces: np.ndarray
    input_face: np.ndarray
    vertex_map: np.ndarray
    n_input_faces: int
    partner: np.ndarray
    flipped: np.ndarray
    n_nonmanifold_edges: int
    adjacency: object = None
    areas: np.ndarray | None = None
    scale: float = 1.0
    defects: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    source: tuple | None = field(default=None, repr=False)
    n_components: int = 0

    @property
    def n_faces(self):
        return int(self.faces.shape[0])

    @property
    def has_defects(self):
        return any(self.defects.values())

    def matches(self, vertices, faces):
        """Whether this working copy was made from arrays with these very contents.

        Compared by a checksum of the contents taken when the copy was made, so
        an array edited in place since then no longer matches (the copy would
        be stale); without a checksum (``prepare_mesh(..., checksum=False)``,
        for callers that segment at once), only the same array objects match.
        """
        if self.source is None:
            return False
        v0, f0, sums = self.source
        if sums is None:
            return vertices is v0 and faces is f0
        return _contents_checksum(vertices, faces) == sums

    def working_curvatures(self, k1, k2):
        """Per-input-vertex principal curvatures moved to the working vertices.

        Where the faces around a working vertex were mostly flipped, the sign of
        the curvature measured on the input's orientation is reversed too.
        """
        a, b = self.working_values(k1), self.working_values(k2)
        n = self.vertices.shape[0]
        votes = np.bincount(self.faces.ravel(), weights=np.repeat(np.where(self.flipped, 1.0, -1.0), 3),
                            minlength=n)
        turn = votes > 0
        return np.where(turn, -b, a), np.where(turn, -a, b)

    def input_labels(self, labels):
        """Labels of the input faces from labels of the working faces, shape (n_input_faces,)."""
        return np.asarray(labels)[self.partner]

    def working_values(self, values):
        """Per-input-vertex values (e.g. curvatures) moved to the working vertices
        (the mean over the input vertices welded into each)."""
        values = np.asarray(values, np.float64)
        ok = self.vertex_map >= 0
        n = self.vertices.shape[0]
        total = np.bincount(self.vertex_map[ok], weights=values[ok], minlength=n)
        count = np.bincount(self.vertex_map[ok], minlength=n)
        return total / np.maximum(count, 1)


def _contents_checksum(vertices, faces):
    """(shape, dtype, CRC-32 of the bytes) of both arrays: about 0.25 s per 10M faces."""
    import zlib

    out = []
    for x in (vertices, faces):
        a = np.ascontiguousarray(x)
        out.append((a.shape, a.dtype.str, zlib.crc32(a.data)))
    return tuple(out)


def prepare_mesh(vertices: ArrayLike, faces: ArrayLike, name: str = "input",
                 weld_tolerance: float = WELD_TOLERANCE, *, checksum: bool = True) -> PreparedMesh:
    """Make the working copy of a triangle mesh (see the module doc).

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    name : str, the mesh's name in messages.
    weld_tolerance : float, boundary welding distance as a fraction of the
        bounding-box diagonal (0 = exact welding only).
    checksum : bool
        Record a checksum of the input's contents, so that
        :meth:`PreparedMesh.matches` (``segment(..., prepared=)``) refuses arrays
        edited in place since; False for a caller that segments at once.

    Returns
    -------
    PreparedMesh

    Raises
    ------
    MeshError when there is nothing to segment (no faces, no area) or the
    arrays are invalid (indices out of range, NaN/inf coordinates).
    """
    v, f = check_arrays(vertices, faces, name)
    notes = []
    n_in = f.shape[0]
    used = _used(f, v.shape[0])
    if used.size < v.shape[0]:
        notes.append(f"{v.shape[0] - used.size} unreferenced vertices ignored")

    # 1. Weld exact duplicates, then near-coincident boundary vertices.
    rep = _weld_exact(v, used)
    n_exact = used.size - _used(rep[used], v.shape[0]).size
    rep, welded_adj = _weld_boundary(v, f, rep, weld_tolerance)
    n_welded = used.size - _used(rep[used], v.shape[0]).size
    if n_welded:
        extra = n_welded - n_exact
        notes.append(f"{n_welded} vertices welded to coincident ones ({n_exact} exact duplicates"
                     + (f", {extra} boundary vertices within {weld_tolerance:g} of the diagonal"
                        if extra else "") + "): unwelded seams and duplicate vertices joined")
    # (No vertex welded: every used vertex is its own representative, rep[f] == f.)
    wf = f if n_welded == 0 else rep[f]

    # 2. Degenerate and duplicate faces leave the working mesh.
    scale = unit_scale(v)
    areas = face_areas(v * scale, wf)
    total = areas.sum()
    if not np.isfinite(total) or total <= 0:
        raise MeshError(f"mesh {name}: its {n_in} faces have no area: nothing to segment")
    degenerate, duplicate = _degenerate_and_duplicate(wf, areas, total)
    keep = ~(degenerate | duplicate)
    notes += _dropped_notes(degenerate, duplicate)
    kept: np.ndarray = np.flatnonzero(keep).astype(index_dtype(n_in))
    if kept.size < n_in:
        wf = wf[kept]

    wv, wf, new_id, vertex_map = _compact_vertices(v, f, wf, rep, share=not checksum)

    # 3. Consistent orientation, outward on closed components. The welding step's
    # adjacency is still right when no face left: only the vertex ids changed, and
    # new_id keeps their order (so every sorted array stays sorted); with every vertex
    # kept new_id is the identity and the adjacency is the working mesh's as it is.
    if welded_adj is not None and kept.size == n_in and wv.shape[0] == v.shape[0]:
        adj = welded_adj
    elif welded_adj is not None and kept.size == n_in:
        adj = dataclasses.replace(welded_adj, edges=new_id[welded_adj.edges],
                                  nonmanifold_edges=new_id[welded_adj.nonmanifold_edges],
                                  boundary_edges=new_id[welded_adj.boundary_edges])
    else:
        adj = face_adjacency(wf)
    working_areas = areas[kept]
    wf, flipped, orient_notes, n_components = orient_faces(wv * scale, wf, adj, working_areas)
    if flipped.any() and adj.same_direction is not None:  # (directions of the oriented faces)
        adj = dataclasses.replace(adj, same_direction=adj.same_direction
                                  ^ flipped[adj.pairs[:, 0]] ^ flipped[adj.pairs[:, 1]])
    notes += orient_notes
    n_nm = int(adj.nonmanifold_edges.shape[0])
    if n_nm:
        notes.append(f"{n_nm} non-manifold edges (3 or more faces): the faces around each are "
                     "linked pairwise")

    partner = np.empty(n_in, index_dtype(n_in))
    partner[kept] = np.arange(kept.size)
    lost = np.flatnonzero(~keep)
    if lost.size:
        partner[lost] = _partners(v, rep[f], lost, wf, new_id[rep[f][lost]], wv)
    defects = {"welded": int(n_welded), "degenerate": int(degenerate.sum()),
               "duplicate": int(duplicate.sum()), "flipped": int(flipped.sum()),
               "nonmanifold": n_nm, "unorientable": int(any("cannot be oriented" in x for x in notes))}
    return PreparedMesh(vertices=wv, faces=wf, input_face=kept, vertex_map=vertex_map,
                        n_input_faces=n_in, partner=partner, flipped=flipped,
                        n_nonmanifold_edges=n_nm, adjacency=adj, n_components=n_components,
                        areas=_areas_after_flips(working_areas, wv * scale, wf, flipped),
                        scale=scale, defects=defects,
                        notes=notes, source=(vertices, faces,
                                             _contents_checksum(vertices, faces) if checksum else None))


def _compact_vertices(v, f, wf, rep, share):
    """The working vertices (those ``wf`` uses, in their order) and faces numbered in them.

    With ``share`` (a caller that segments at once), a mesh with nothing to weld, drop
    or renumber (the usual case) keeps the input's arrays, as read-only views: no copy
    of the vertices and faces (48 bytes per face) alive beside the input's for the
    whole run. Without it (a working copy kept for later calls) the copy is the
    working mesh's own, so editing the input in place cannot change it.

    Returns
    -------
    wv : (n_working, 3) float array; wf : (n_working_faces, 3) int array;
    new_id : (n_vertices,) int array, working id of each vertex (-1: unused);
    vertex_map : (n_vertices,) int array, working id of each input vertex's representative.
    """
    wv_ids = _used(wf, v.shape[0])
    new_id = np.full(v.shape[0], -1, index_dtype(v.shape[0]))
    new_id[wv_ids] = np.arange(wv_ids.size)
    if share and wv_ids.size == v.shape[0]:
        wv = _read_only(v)
        wf = _read_only(wf) if wf is f else wf.astype(new_id.dtype, copy=False)
    else:
        wv = v[wv_ids]
        wf = new_id[wf]
    return wv, wf, new_id, np.where(rep >= 0, new_id[np.maximum(rep, 0)], -1)


def _read_only(a):
    """A view of ``a`` that cannot be written through (``a`` itself is left as it was)."""
    view = a.view()
    view.flags.writeable = False
    return view


def _dropped_notes(degenerate, duplicate):
    notes = []
    if degenerate.any():
        notes.append(f"{int(degenerate.sum())} of {degenerate.size} faces have zero area; they "
                     "take the label of a neighbouring face")
    if duplicate.any():
        notes.append(f"{int(duplicate.sum())} duplicate faces (the same three vertices twice); "
                     "they take the label of their twin")
    return notes


def _degenerate_and_duplicate(wf, areas, total):
    """(degenerate, duplicate): faces with a repeated corner or no area, and every copy of
    a face but the first (not counting degenerate ones), shape (n_faces,) each."""
    n_in = wf.shape[0]
    repeated = (wf[:, 0] == wf[:, 1]) | (wf[:, 1] == wf[:, 2]) | (wf[:, 0] == wf[:, 2])
    degenerate = repeated | (areas <= 1e-14 * total)
    key = np.sort(wf, axis=1)
    # A lexsort, not chunks.equal_rows: faces in file order come nearly sorted by
    # their corner ids, which its passes exploit (2.4M faces: 0.35 s against 0.9 s).
    order = np.lexsort((np.arange(n_in), key[:, 2], key[:, 1], key[:, 0]))
    ks = key[order]
    dup_sorted = np.zeros(n_in, bool)
    dup_sorted[1:] = np.all(ks[1:] == ks[:-1], axis=1)
    duplicate = np.zeros(n_in, bool)
    duplicate[order] = dup_sorted
    duplicate &= ~degenerate
    return degenerate, duplicate


def _used(indices, n):
    """Sorted distinct values of an index array (bincount: faster than unique)."""
    return np.flatnonzero(np.bincount(np.asarray(indices).ravel(), minlength=n))


def _weld_exact(v, used):
    """Representative vertex of each input vertex: the first one at the same position."""
    rep = np.full(v.shape[0], -1, np.int64)
    # Hashed rows, not a lexsort of the coordinates: 0.8 -> 0.65 s for the 1.2M vertices
    # of the 2.4M-face benchmark mesh, 1.1 -> 0.2 s in random order (a scan's points).
    order, new = equal_rows(v[used])  # (used is sorted: ids increase within a group)
    group_first = used[order][new]  # the smallest id of each position (ids sorted within ties)
    rep[used[order]] = group_first[np.cumsum(new) - 1]
    return rep


def _weld_boundary(v, f, rep, tolerance):
    """Also merge boundary vertices (after exact welding) within ``tolerance`` x diagonal.

    Returns
    -------
    rep : (n_vertices,) int64 array, the representative of each input vertex.
    adjacency : FaceAdjacency of ``rep[f]`` when this step welded nothing (it is
        then the working mesh's, up to vertex ids), else None.
    """
    if tolerance <= 0:
        return rep, None
    wf = rep[f]
    adj = face_adjacency(wf)
    boundary = _used(adj.boundary_edges, v.shape[0])
    if boundary.size < 2:
        return rep, adj
    from scipy.spatial import cKDTree

    diag = float(np.linalg.norm(np.ptp(v[_used(wf, v.shape[0])], axis=0)))
    pairs = cKDTree(v[boundary]).query_pairs(tolerance * diag, output_type="ndarray")
    if pairs.size == 0:
        return rep, adj
    n = boundary.size
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    first = np.full(comp.max() + 1, -1, np.int64)
    first[comp[::-1]] = boundary[::-1]  # the smallest vertex id of each group
    lookup = np.arange(v.shape[0])
    lookup[boundary] = first[comp]
    return np.where(rep >= 0, lookup[np.maximum(rep, 0)], -1), None


def _areas_after_flips(areas, v, f, flipped):
    """Face areas of the oriented faces: ``areas`` (of the faces before orienting), recomputed
    where a face was reversed (the same area, up to the rounding of the other corner order),
    so the result is bit for bit what ``face_areas(v, f)`` gives."""
    if flipped.any():
        areas = areas.copy()
        areas[flipped] = face_areas(v, f[flipped])
    return areas


def _partners(v, input_faces, lost, wf, lost_working_vertices, wv):
    """Working face each lost input face takes its label from."""
    n_w, nv = wf.shape[0], wv.shape[0]
    inc = sp.csr_matrix((np.ones(wf.size), (np.repeat(np.arange(n_w), 3), wf.ravel())),
                        shape=(n_w, nv)).T.tocsr()
    out = np.full(lost.size, -1, np.int64)
    lw = lost_working_vertices
    ok = np.any(lw >= 0, axis=1)
    if ok.any():
        sel = np.flatnonzero(ok)
        rows = np.repeat(np.arange(sel.size), 3)
        cols = lw[sel].ravel()
        good = cols >= 0
        q = sp.csr_matrix((np.ones(int(good.sum())), (rows[good], cols[good])),
                          shape=(sel.size, nv))
        shared = (q @ inc).tocsr()
        has = np.diff(shared.indptr) > 0
        from .coarsen import row_argmax

        best = row_argmax(shared)
        out[sel[has]] = best[has]
    missing = out < 0
    if missing.any():
        from scipy.spatial import cKDTree

        centers = wv[wf].mean(axis=1)
        _, near = cKDTree(centers).query(v[input_faces[lost[missing]]].mean(axis=1))
        out[missing] = near
    return out
