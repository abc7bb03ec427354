"""The numerical pipeline: curvatures in, face labels out (numpy/scipy only).

``segment`` chains the stages in the order data flows:
shape index (:mod:`.shape_index`) -> dual graph and weights
(:mod:`.dual_graph`) -> spectral embedding (:mod:`.spectral`) -> Cheeger
sweep (:mod:`.cheeger`) -> recursive bisection (:mod:`.recursive`); the steps
of one run are the functions of :mod:`.stages`.
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterator

import numpy as np

from ..errors import MeshError, ParameterError
from .presets import DEFAULT_PRESET, resolve_options
from .hierarchy import Hierarchy
from .repair import PreparedMesh, prepare_mesh
from .reprs import ShortRepr
from .geometry import mesh_geometry
from .stages import (Postprocess, Stopwatch, check_request, cut_hierarchy, face_signals,
                     link_weights, similarity_graph)

if TYPE_CHECKING:
    from .._types import ArrayLike, Labels, Progress

__all__ = ["Segmentation", "segment", "segment_prepared"]


@dataclass(eq=False, repr=False)
class Segmentation(ShortRepr):
    """Result of :func:`segment`.

    Attributes
    ----------
    labels : (n_faces,) int64 array, segment id per face, 0..n_segments-1,
        numbered by each segment's smallest face index.
    shape_index : (n_faces,) float64 array in [0, 1], NaN on flat faces.
    curvedness : (n_faces,) float64 array, 1 / length.
    flat : (n_faces,) bool array.
    hierarchy : Hierarchy, every split made (read coarser levels with
        :meth:`labels_at`).
    preset : str
    params : dict, the full parameter set used.
    timings : dict, wall seconds per stage (``eigen`` = the eigensolves,
        ``cuts`` = the rest of the recursion).
    cpu_timings : dict, CPU seconds per stage (same keys).
    notes : list of str, defects found in the input and what was done about them.
    """

    labels: np.ndarray
    shape_index: np.ndarray
    curvedness: np.ndarray
    flat: np.ndarray
    hierarchy: Hierarchy
    preset: str
    params: dict
    timings: dict = field(default_factory=dict)
    cpu_timings: dict = field(default_factory=dict)
    postprocess: Postprocess | None = field(default=None, repr=False)
    notes: list = field(default_factory=list)

    @property
    def n_segments(self) -> int:
        return int(self.labels.max()) + 1 if self.labels.size else 0

    @property
    def n_levels(self) -> int:
        """The largest count :meth:`labels_at` can give (every recorded split)."""
        return self.hierarchy.max_segments

    def labels_at(self, n_segments: int) -> Labels:
        """Read the labels with exactly ``n_segments`` parts off the hierarchy (no recomputation).

        Any count from 1 to :attr:`n_levels`: coarser than the result by undoing
        the last splits, finer (automatic runs record a few levels beyond where
        they stopped) by doing the next ones. The same boundary clean-up as for
        ``labels`` is applied; it never removes a part.

        Parameters
        ----------
        n_segments : int
            From 1 to :attr:`n_levels`.

        Returns
        -------
        (n_faces,) int64 array
            One label per input face, numbered in order of each part's first face.

        See Also
        --------
        labels_at_score : Labels at a threshold on the cut scores instead of a count.

        Examples
        --------
        >>> import pymeshlab, meshlab_spectral
        >>> ms = pymeshlab.MeshSet()
        >>> ms.create_torus(hsubdiv=48, vsubdiv=24)
        >>> seg = meshlab_spectral.segment_meshset(ms, 4)
        >>> [int(seg.labels_at(k).max()) + 1 for k in (1, 2, 3, 4)]
        [1, 2, 3, 4]
        """
        return self._finish(self.hierarchy.labels(int(n_segments)))

    def labels_at_score(self, max_score: float) -> Labels:
        """Labels after every recorded split whose stopping score is at most ``max_score``
        (and whose parent split is kept): "coarser" or "finer" without a count.

        ``params["max_score"]`` gives the automatic result (when the run was
        automatic); a smaller value merges parts, a larger one (up to the
        exploration limit) splits more.
        """
        return self._finish(self.hierarchy.labels_at_score(float(max_score)))

    def _finish(self, labels):
        return self.postprocess(labels) if self.postprocess is not None else labels

    def tree(self) -> dict:
        """The hierarchy as a JSON-ready dict.

        Returns
        -------
        dict with ``nodes`` (each: ``id``, ``parent`` (-1 for the root),
        ``children`` ([] for a leaf), ``depth``, ``area`` (fraction of the
        surface), ``faces`` (input faces it holds), and for split
        nodes the split's ``order``, ``kind``, ``ratio``, ``score``, ``cut``,
        ``length`` and ``crease``), ``chosen`` (the segment count of
        ``labels``), ``levels`` (the largest count available), and ``labels``:
        for every leaf of the chosen level, the final label most of its faces
        carry (the boundary clean-up can move a few faces).
        """
        h = self.hierarchy
        total = h.nodes[0].area or 1.0
        split_of = {sp.node: (i, sp) for i, sp in enumerate(h.splits)}
        # Input faces per recursion node (nodes may be coarse aggregates or polygons).
        n_base = h.face_map.size if h.face_map is not None else h.nodes[0].faces.size
        base = self._input_face_raw(np.arange(n_base))
        graph_node = h.face_map[base] if h.face_map is not None else base
        per_node = np.bincount(graph_node, minlength=h.nodes[0].faces.size)
        nodes = []
        for node in h.nodes:
            d = {"id": node.id, "parent": node.parent, "children": list(node.children or []),
                 "depth": node.depth, "area": node.area / total,
                 "faces": int(per_node[node.faces].sum())}
            if node.id in split_of:
                i, sp = split_of[node.id]
                d.update(order=i, kind=sp.kind, ratio=_num(sp.ratio), score=_num(sp.score),
                         cut=_num(sp.cut), length=_num(sp.length), crease=_num(sp.crease))
            nodes.append(d)
        chosen = h.n_chosen or h.max_segments
        final = self.labels_at(chosen)
        # The final label of a leaf: the most common label among the input faces
        # whose graph node belongs to it (the clean-up may move a few faces).
        face_leaf = self._input_face_raw(h.leaf_ids(chosen))
        labels_of_leaf = {}
        for leaf in np.unique(face_leaf):
            labels_of_leaf[str(int(leaf))] = int(np.bincount(final[face_leaf == leaf]).argmax())
        return {"nodes": nodes, "chosen": chosen, "levels": h.max_segments,
                "labels": labels_of_leaf}

    def _input_face_raw(self, raw):
        """Graph-node labels moved to the input faces (without the boundary clean-up)."""
        post = self.postprocess
        lab = np.asarray(raw)
        if post is not None and post.project is not None:
            lab = lab[post.project]
        if post is not None and post.partner is not None:
            lab = lab[post.partner]
        return lab


def _num(x):
    x = float(x)
    return x if np.isfinite(x) else None


def segment(vertices: ArrayLike, faces: ArrayLike, k1: ArrayLike, k2: ArrayLike,
            n_segments: int | None = None, preset: str = DEFAULT_PRESET, *, seed: int = 0,
            name: str = "input", progress: Progress | None = None,
            prepared: PreparedMesh | None = None, face_groups: ArrayLike | None = None,
            threads: int | None = 1, repair: bool = True, diameters: ArrayLike | None = None,
            **options) -> Segmentation:
    """Segment a triangle mesh into parts by recursive spectral Cheeger cuts.

    Ordinary defects (duplicate vertices, unwelded seams, zero-area and
    duplicate faces, inconsistent orientation, non-manifold edges) are handled
    on a working copy (:func:`~.repair.prepare_mesh`); every input face gets a
    label, in the input's order, and ``Segmentation.notes`` says what was
    found and done.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
        Vertex positions, any unit.
    faces : (n_faces, 3) int array
        Triangles as vertex indices.
    k1, k2 : (n_vertices,) float arrays
        Principal curvatures per input vertex, in any order (sorted here),
        with pymeshlab's sign convention (positive mean curvature on a convex
        sphere with outward normals).
    n_segments : int, optional
        Number of segments; ``None`` lets the stopping rule decide.
    preset : str
        A key of :data:`meshlab_spectral.core.presets.PRESETS`.
    seed : int
        Seed of every random start vector.
    name : str
        The mesh's name in error messages.
    progress : callable, optional
        ``progress(n_done, n_total)`` as parts are made.
    prepared : PreparedMesh, optional
        :func:`~.repair.prepare_mesh` of these very arrays (verified), so a
        caller that prepared the mesh first does not pay for it twice.
    face_groups : (n_faces,) int array, optional
        Faces that must share a label (the triangles of one input polygon).
    threads : int or None
        BLAS/OpenMP threads during the call (restored afterwards); None leaves
        the caller's setting. 1 is the fastest for these small dense and sparse
        solves, and does not slow down 10x or more on a busy machine.
    repair : bool
        False refuses a mesh with defects (a MeshError listing them) instead
        of handling them.
    diameters : (n_vertices,) float array, optional
        The shape diameter per input vertex (length; pymeshlab's
        ``compute_scalar_by_shape_diameter_function_per_vertex``,
        :func:`meshlab_spectral.meshlab.curvature.shape_diameter`), read by the
        ``thickness`` option (required when it is on).
    **options
        Overrides of the preset's values (see ``OPTION_DOCS``).

    Returns
    -------
    Segmentation
        Labels per input face, the hierarchy they were read from, the shape index
        and curvedness per face, timings and notes.

    See Also
    --------
    meshlab_spectral.segment_meshset : The same on a pymeshlab MeshSet or a file.
    meshlab_spectral.apply : Segment a MeshSet's current mesh and write the result into it.

    Examples
    --------
    A torus in two parts (pymeshlab makes the mesh and its curvatures):

    >>> import pymeshlab
    >>> from meshlab_spectral import principal_curvatures, segment
    >>> ms = pymeshlab.MeshSet()
    >>> ms.create_torus(hsubdiv=48, vsubdiv=24)
    >>> v, f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    >>> seg = segment(v, f, *principal_curvatures(v, f), n_segments=2)
    >>> seg.n_segments, seg.labels.shape
    (2, (2304,))

    Every coarser count is read off the same hierarchy:

    >>> sorted(set(seg.labels_at(1).tolist()))
    [0]
    """
    params = resolve_options(preset, options)
    if prepared is None:
        prepared = prepare_mesh(vertices, faces, name, checksum=False)
    elif not prepared.matches(vertices, faces):
        raise ParameterError(f"mesh {name}: prepared= was made from other arrays")
    nv = np.asarray(vertices).shape[0]
    k1 = np.asarray(k1, np.float64)
    k2 = np.asarray(k2, np.float64)
    if k1.shape != (nv,) or k2.shape != (nv,):
        raise ParameterError(f"mesh {name}: curvature arrays must have shape ({nv},), "
                             f"got {k1.shape} and {k2.shape}")
    k1w, k2w = prepared.working_curvatures(k1, k2)
    if diameters is not None:
        diameters = prepared.working_values(_per_vertex(diameters, nv, "diameters", name))
    return segment_prepared(prepared, k1w, k2w, n_segments, preset, seed=seed, name=name,
                            progress=progress, face_groups=face_groups, threads=threads,
                            repair=repair, diameters=diameters, **params)


def segment_prepared(prepared: PreparedMesh, k1: ArrayLike, k2: ArrayLike,
                     n_segments: int | None = None, preset: str = DEFAULT_PRESET, *,
                     seed: int = 0, name: str = "input", progress: Progress | None = None,
                     face_groups: ArrayLike | None = None, threads: int | None = 1,
                     repair: bool = True, diameters: ArrayLike | None = None,
                     **options) -> Segmentation:
    """:func:`segment` on a working copy, with curvatures (and ``diameters``) per
    *working* vertex.

    The host layer computes curvatures on ``prepared.vertices`` and
    ``prepared.faces`` directly (pymeshlab needs the repaired copy anyway)
    and calls this. Parameters as :func:`segment`; ``face_groups`` is per
    input face.
    """
    params = resolve_options(preset, options)
    if not repair and prepared.has_defects:
        raise MeshError(f"mesh {name}: " + "; ".join(prepared.notes)
                        + " (repair=False / --strict refuses such meshes)")
    working_diameters = None
    if params["thickness"]:
        if diameters is None:
            raise ParameterError(f"mesh {name}: the thickness option needs the shape diameter "
                                 "per vertex (diameters=...; segment_meshset and the command "
                                 "line compute it with pymeshlab)")
        working_diameters = _per_vertex(diameters, prepared.vertices.shape[0], "diameters",
                                        name)
    args = (prepared, k1, k2, n_segments, preset, params, seed, name, progress, face_groups,
            working_diameters)
    if threads is None:
        return _segment(*args)
    with blas_threads(int(threads)):
        return _segment(*args)


def _per_vertex(values, n, what, name):
    """``values`` as an (n,) float64 array, or a ParameterError naming ``what``."""
    values = np.asarray(values, np.float64)
    if values.shape != (n,):
        raise ParameterError(f"mesh {name}: the {what} array must have shape ({n},), "
                             f"got {values.shape}")
    return values


_LIMIT_LOCK = threading.Lock()
_LIMIT: dict = {"depth": 0, "limiter": None}


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """BLAS/OpenMP thread pools limited to ``n`` threads while inside; restored after.

    The limit is process-wide, so calls that overlap in several threads share one:
    the first to enter sets it, the last to leave restores the caller's setting
    (with one limiter per call, the second call saved the first one's limit as
    "original" and left BLAS at 1 thread for good).
    """
    from threadpoolctl import threadpool_limits

    with _LIMIT_LOCK:
        if _LIMIT["depth"] == 0:
            _LIMIT["limiter"] = threadpool_limits(limits=n)
        _LIMIT["depth"] += 1
    try:
        yield
    finally:
        with _LIMIT_LOCK:
            _LIMIT["depth"] -= 1
            if _LIMIT["depth"] == 0:
                _LIMIT["limiter"].restore_original_limits()
                _LIMIT["limiter"] = None


def _segment(prep, k1, k2, n_segments, preset, params, seed, name, progress, face_groups,
             diameters):
    watch = Stopwatch()
    f, adj, areas, unit = prep.faces, prep.adjacency, prep.areas, prep.scale
    # Work on the mesh scaled by a power of two (exact; see unit_scale): lengths
    # and areas cannot overflow, and every result is independent of the scale.
    v = prep.vertices * unit
    n_segments, k1, k2, face_groups = check_request(prep, k1, k2, n_segments, name, face_groups)
    watch.lap("checks")
    geometry = mesh_geometry(v, f, adj, areas, params, prep.n_components)
    watch.lap("graph")  # (links and dihedral angles: the graph's own inputs)
    sig = face_signals(v, f, adj, areas, unit, k1, k2, params, geometry.scale,
                       geometry.theta)
    watch.lap("shape_index")
    weights, lengths, cell, by_area = link_weights(v, f, areas, geometry, sig, params,
                                                   diameters)
    pairs = geometry.links.pairs
    si, curvedness, flat, total_area = sig.shape_index, sig.curvedness, sig.flat, sig.total_area
    # Gone before the graph's matrices are made (their peak is the run's at 10M faces):
    # the links' lengths and angles, the vertices (24 bytes per vertex) and the signals'
    # field maker, which holds them (and, once used, the normals and the Laplacian).
    del geometry, v, sig
    graph = similarity_graph(pairs, weights, lengths, areas, cell, by_area)
    del weights, lengths, pairs
    watch.lap("graph")
    hier, base, base_area, groups, coarse = cut_hierarchy(
        graph, areas, total_area, n_segments, face_groups, params, seed, progress, watch)
    del graph  # its full-size lengths are not read again (the clean-up runs on ``base``)
    post = Postprocess(base, base_area, int(params["refine_rounds"]), 0.0,
                       enabled=bool(params["refine_rounds"]) or coarse is not None,
                       project=groups, partner=prep.partner)
    labels = post(hier.labels())
    watch.lap("refine")
    # The eigensolves are part of "cuts"; report them as their own stage.
    for into, spent in ((watch.wall, hier.solve_seconds[0]), (watch.cpu, hier.solve_seconds[1])):
        into["eigen"] = spent
        into["cuts"] = max(into["cuts"] - spent, 0.0)
    back = prep.partner  # per input face
    return Segmentation(labels=labels, shape_index=si[back],
                        curvedness=(curvedness * unit)[back], flat=flat[back],
                        hierarchy=hier, preset=preset, params=params, timings=watch.wall,
                        cpu_timings=watch.cpu, postprocess=post, notes=list(prep.notes))

