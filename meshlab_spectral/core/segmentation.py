"""The numerical pipeline: curvatures in, face labels out (numpy/scipy only).

``segment`` chains the stages in the order data flows:
shape index (:mod:`.shape_index`) -> dual graph and weights
(:mod:`.dual_graph`) -> spectral embedding (:mod:`.spectral`) -> Cheeger
sweep (:mod:`.cheeger`) -> recursive bisection (:mod:`.recursive`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from . import dual_graph as dg
from . import shape_index as shp
from . import surface_scale as ss
from .coarsen import aggregate_graph, coarsen_graph
from ..errors import MeshError, ParameterError
from .presets import DEFAULT_PRESET, resolve_options
from .hierarchy import Hierarchy, canonical_labels
from .recursive import recursive_bisection
from .refine import merge_fragments, refine_boundaries
from .repair import PreparedMesh, prepare_mesh
from .reprs import ShortRepr

if TYPE_CHECKING:
    from .._types import ArrayLike, Labels, Progress

__all__ = ["Segmentation", "segment", "segment_prepared", "smooth_face_values"]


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
    postprocess: _Postprocess | None = field(default=None, repr=False)
    notes: list = field(default_factory=list)

    @property
    def n_segments(self) -> int:
        return int(self.labels.max()) + 1 if self.labels.size else 0

    @property
    def n_levels(self) -> int:
        """The largest count :meth:`labels_at` can give (every recorded split)."""
        return self.hierarchy.max_segments

    def labels_at(self, n_segments: int) -> Labels:
        """Labels with exactly ``n_segments`` parts, read off the hierarchy (no recomputation).

        Any count from 1 to :attr:`n_levels`: coarser than the result by undoing
        the last splits, finer (automatic runs record a few levels beyond where
        they stopped) by doing the next ones. The same boundary clean-up as for
        ``labels`` is applied; it never removes a part.

        Returns
        -------
        (n_faces,) int64 array, one label per input face.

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


def smooth_face_values(values, adjacency, areas, rounds):
    """Area-weighted averaging of per-face values over the dual graph.

    Each round replaces a face's value by the area-weighted mean over the face
    and its edge neighbours (a ``rounds``-ring neighbourhood in all).

    Parameters
    ----------
    values : (n_faces, ...) float array
    adjacency : FaceAdjacency
    areas : (n_faces,) float array
    rounds : int >= 0

    Returns
    -------
    (n_faces, ...) float64 array.
    """
    x = np.asarray(values, np.float64)
    if rounds <= 0:
        return x.copy()
    n = x.shape[0]
    p, q = adjacency.pairs[:, 0], adjacency.pairs[:, 1]
    w = sp.csr_matrix((np.ones(2 * p.size), (np.concatenate([p, q]), np.concatenate([q, p]))),
                      shape=(n, n)) + sp.identity(n, format="csr")
    w = w @ sp.diags(areas)
    w = sp.diags(1.0 / np.asarray(w.sum(axis=1)).ravel()) @ w
    for _ in range(int(rounds)):
        x = w @ x
    return x


def _edge_bend(field_, vertices, links):
    """Fixed-scale bend (radians, signed) of every EDGE link across its shared edge;
    NaN for links without an edge (their own dihedral angle is used)."""
    out = np.full(links.pairs.shape[0], np.nan)
    edge = links.kind == dg.EDGE
    out[edge] = field_.bend(vertices, links.edges[edge])
    return out


class _Stopwatch:
    """Wall and CPU seconds per named stage."""

    def __init__(self):
        self.wall, self.cpu = {}, {}
        self._t = time.perf_counter()
        self._c = time.process_time()

    def lap(self, name):
        t, c = time.perf_counter(), time.process_time()
        self.wall[name] = self.wall.get(name, 0.0) + t - self._t
        self.cpu[name] = self.cpu.get(name, 0.0) + c - self._c
        self._t, self._c = t, c


def segment(vertices: ArrayLike, faces: ArrayLike, k1: ArrayLike, k2: ArrayLike,
            n_segments: int | None = None, preset: str = DEFAULT_PRESET, *, seed: int = 0,
            name: str = "input", progress: Progress | None = None,
            prepared: PreparedMesh | None = None, face_groups: ArrayLike | None = None,
            threads: int | None = 1, repair: bool = True, **options) -> Segmentation:
    """Segment a triangle mesh into parts by recursive spectral Cheeger cuts.

    Ordinary defects (duplicate vertices, unwelded seams, zero-area and
    duplicate faces, inconsistent orientation, non-manifold edges) are handled
    on a working copy (:func:`~.repair.prepare_mesh`); every input face gets a
    label, in the input's order, and ``Segmentation.notes`` says what was
    found and done.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    k1, k2 : (n_vertices,) float arrays
        Principal curvatures per input vertex, in any order (sorted here),
        with pymeshlab's sign convention (positive mean curvature on a convex
        sphere with outward normals).
    n_segments : int, optional
        Number of segments; ``None`` lets the stopping rule decide.
    preset : str, see :data:`meshlab_spectral.core.presets.PRESETS`.
    seed : int, seed of every random start vector.
    name : str, the mesh's name in error messages.
    progress : callable(n_done, n_total), optional.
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
    **options : overrides of the preset's values (see ``OPTION_DOCS``).

    Returns
    -------
    Segmentation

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
    k1 = np.asarray(k1, np.float64)
    k2 = np.asarray(k2, np.float64)
    nv = np.asarray(vertices).shape[0]
    if k1.shape != (nv,) or k2.shape != (nv,):
        raise ParameterError(f"mesh {name}: curvature arrays must have shape ({nv},), "
                             f"got {k1.shape} and {k2.shape}")
    k1w, k2w = prepared.working_curvatures(k1, k2)
    return segment_prepared(prepared, k1w, k2w, n_segments, preset, seed=seed, name=name,
                            progress=progress, face_groups=face_groups, threads=threads,
                            repair=repair, **params)


def segment_prepared(prepared: PreparedMesh, k1: ArrayLike, k2: ArrayLike,
                     n_segments: int | None = None, preset: str = DEFAULT_PRESET, *,
                     seed: int = 0, name: str = "input", progress: Progress | None = None,
                     face_groups: ArrayLike | None = None, threads: int | None = 1,
                     repair: bool = True, **options) -> Segmentation:
    """:func:`segment` on a working copy, with curvatures per *working* vertex.

    The host layer computes curvatures on ``prepared.vertices`` and
    ``prepared.faces`` directly (pymeshlab needs the repaired copy anyway)
    and calls this. Parameters as :func:`segment`; ``face_groups`` is per
    input face.
    """
    params = resolve_options(preset, options)
    if not repair and prepared.has_defects:
        raise MeshError(f"mesh {name}: " + "; ".join(prepared.notes)
                        + " (repair=False / --strict refuses such meshes)")
    if threads is None:
        return _segment(prepared, k1, k2, n_segments, preset, params, seed, name, progress,
                        face_groups)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(threads)):
        return _segment(prepared, k1, k2, n_segments, preset, params, seed, name, progress,
                        face_groups)


def _segment(prep, k1, k2, n_segments, preset, params, seed, name, progress, face_groups):
    watch = _Stopwatch()
    f, adj, areas, unit = prep.faces, prep.adjacency, prep.areas, prep.scale
    # Work on the mesh scaled by a power of two (exact; see unit_scale): lengths
    # and areas cannot overflow, and every result is independent of the scale.
    v = prep.vertices * unit
    n_faces = f.shape[0]
    if n_segments is not None and not (isinstance(n_segments, (int, np.integer))
                                       and not isinstance(n_segments, bool)):
        raise ParameterError(f"n_segments must be an integer or None, got {n_segments!r}")
    if n_segments is not None:
        n_segments = int(n_segments)  # numpy's small integer types overflow in the arithmetic below
    if n_segments is not None and not 1 <= n_segments <= n_faces:
        extra = (f" (of its {prep.n_input_faces} faces, {prep.n_input_faces - n_faces} have no "
                 "area or repeat another)" if n_faces < prep.n_input_faces else "")
        raise ParameterError(f"n_segments={n_segments} must be between 1 and the number of "
                             f"faces ({n_faces}){extra}")
    k1 = np.asarray(k1, np.float64)
    k2 = np.asarray(k2, np.float64)
    if k1.shape != (v.shape[0],) or k2.shape != (v.shape[0],):
        raise ParameterError(f"mesh {name}: curvature arrays must have shape ({v.shape[0]},), "
                             f"got {k1.shape} and {k2.shape}")
    if not (np.all(np.isfinite(k1)) and np.all(np.isfinite(k2))):
        raise ParameterError(f"mesh {name}: curvature arrays contain NaN or inf")
    if face_groups is not None:
        face_groups = np.asarray(face_groups, np.int64)
        if face_groups.shape != (prep.n_input_faces,):
            raise ParameterError(f"mesh {name}: face_groups has shape {face_groups.shape}, "
                                 f"expected ({prep.n_input_faces},)")
        face_groups = face_groups[prep.input_face]
    watch.lap("checks")

    # Curvatures (1 / length) in the units of the scaled mesh.
    k1, k2 = shp.sort_principal_curvatures(k1 / unit, k2 / unit)
    total_area = float(areas.sum())
    theta_edges = None

    def field_at(fraction, concave=False):
        # The curvature of the surface at a fixed scale (a fraction of
        # sqrt(area)), from every edge's dihedral angle: independent of how the
        # surface is triangulated (see surface_scale). ``concave``: from the
        # concave edges alone, so nearby convex bends cannot cancel a crease.
        nonlocal theta_edges
        if theta_edges is None:
            theta_edges = dg.dihedral_angles(v, f, adj)
        angles = np.minimum(theta_edges, 0.0) if concave else theta_edges
        return ss.surface_curvature(v, f, adj.edges, angles, fraction * np.sqrt(total_area),
                                    areas=areas)

    if params["curvature_scale"]:
        field = field_at(params["curvature_scale"])
        fk1, fk2 = field.k1, field.k2
    else:
        fk1, fk2 = shp.face_principal_curvatures(f, k1, k2)
    if params["curvature_smoothing"]:
        fk = smooth_face_values(np.stack([fk1, fk2], axis=1), adj, areas,
                                params["curvature_smoothing"])
        fk1, fk2 = fk[:, 0], fk[:, 1]
    scale = shp.mesh_scale(v, f, areas)
    curv = shp.curvedness(fk1, fk2)
    flat = shp.flat_faces(curv, scale, params["flat_threshold"])
    si = shp.shape_index(fk1, fk2)
    si[flat] = np.nan
    watch.lap("shape_index")

    rule = params["band_rule"]
    if params["link_components"]:
        links = dg.face_links(v, f, adj, areas, proximity=params["proximity"],
                              speck_fraction=params["speck_fraction"], scale=scale)
    else:
        links = dg.manifold_links(v, adj)
    # volume="area": parts weigh their surface area everywhere (the embedding's
    # mass, the sweep's volume, the minimum part, the scores): nothing depends on
    # how many triangles cover a region.
    by_area = params["volume"] == "area"
    edge = links.kind == dg.EDGE
    # Lengths are measured in ``length_unit``. With volume="area" that is the
    # edge of a virtual equilateral triangle of area ``cell`` (a fixed fraction
    # of the surface, never the mesh's own triangles), and a face weighs what
    # such triangles would (size = area / cell, volume = 3 area / cell, the
    # degree of a face of an evenly meshed surface): the cut statistics are then
    # in the degree model's units (within ~15 % on an evenly meshed torus; the
    # cell's size cancels out of every score), so the thresholds carry over,
    # while nothing depends on where the triangles are small.
    cell = total_area * 1e-4
    length_unit = np.sqrt(4 * cell / np.sqrt(3)) if by_area else \
        (links.lengths[edge].mean() if edge.any() else 1.0)
    w = dg.edge_weights(v, f, links, si, si_rule=None if rule == "none" else rule,
                        band=tuple(params["band"]), band_weight=params["band_weight"],
                        concavity=params["concavity"], convexity=params["convexity"],
                        edge_length=params["edge_length"], length_unit=length_unit,
                        sharp_angle=params["sharp_angle"], sharp_weight=params["sharp_weight"],
                        sharp_line=params["sharp_line"] * scale,
                        bend=(_edge_bend(field_at(params["bend_scale"], concave=True), v, links)
                              if params["bend_scale"] else None))
    a = dg.similarity_matrix(links, w, n_faces)
    # The plain length of every link, in the weights' unit: each split's cut
    # length and crease strength (the mean similarity factor along the cut).
    plain = dg.similarity_matrix(links, np.maximum(links.lengths / length_unit, 1e-300),
                                 n_faces)
    volume = 3 * areas / cell if by_area else None  # None: the weighted degree
    watch.lap("graph")

    # Automatic mode: parts under min_fragment_fraction of the area are not cut
    # off at all (merging them afterwards would change the count of every level).
    # With one hierarchy for every count, both modes share that floor.
    smallest = params["min_fraction"] if n_segments is not None and not params["one_hierarchy"] \
        else max(params["min_fraction"], params["min_fragment_fraction"])
    min_faces = max(int(params["min_faces"]), int(np.ceil(smallest * n_faces)), 1)
    min_area = float(smallest)
    if n_segments is not None and (not params["one_hierarchy"] or n_segments * smallest > 0.5):
        # A requested count must stay reachable: parts may get as small as a
        # quarter of the average part. With one hierarchy only for counts past
        # what the floor allows (more than the automatic run ever records, at
        # most 2 x 12 + 2 levels), so that every recorded level matches -k K.
        min_faces = max(1, min(min_faces, n_faces // (4 * n_segments)))
        min_area = min(min_area, 0.25 / n_segments)
    # Polygons of the input are atomic: the recursion and the clean-up run on the
    # quotient graph whose nodes are the face groups (weights and volumes summed,
    # exactly as in coarsening), and labels are projected back to faces.
    base, base_area, base_volume, base_faces, groups = a, areas, volume, None, None
    if face_groups is not None:
        groups = np.unique(face_groups, return_inverse=True)[1].ravel()
        m = int(groups.max()) + 1
        face_volume = np.asarray(a.sum(axis=1)).ravel() if volume is None else volume
        base = aggregate_graph(a, groups, m)
        plain = aggregate_graph(plain, groups, m)
        base_area = np.bincount(groups, weights=areas, minlength=m)
        base_volume = np.bincount(groups, weights=face_volume, minlength=m)
        base_faces = np.bincount(groups, minlength=m)
    graph, g_area, g_volume, node_faces, coarse = base, base_area, base_volume, base_faces, None
    # Coarsen only when every requested part can still hold many aggregates.
    if params["coarsen"] and n_faces > params["coarsen_above"] \
            and (n_segments is None or n_segments * 10 <= params["coarsen"]):
        vol = np.asarray(base.sum(axis=1)).ravel() if base_volume is None else base_volume
        coarse = coarsen_graph(base, vol, base_area, int(params["coarsen"]), equal_area=by_area)
        graph, g_area, g_volume = coarse.adjacency, coarse.area, coarse.volume
        plain = aggregate_graph(plain, coarse.groups, graph.shape[0])
        node_faces = np.bincount(coarse.groups, weights=base_faces,
                                 minlength=graph.shape[0]).astype(np.int64)
    watch.lap("coarsen")
    hier = recursive_bisection(
        graph, n_segments, area=g_area, volume=g_volume, split_order=params["split_order"],
        n_vectors=int(params["n_vectors"]), solver=params["solver"], seed=seed,
        min_faces=min_faces, max_score=float(params["max_score"]),
        max_segments=int(params["max_segments"]), multi_sweep=bool(params["multi_sweep"]),
        normalize=bool(params["normalize_rows"]), warm_start=bool(params["warm_start"]),
        progress=progress, node_faces=node_faces, balance=float(params["balance"]),
        forced_score=params["forced_score"], forced_balance=params["forced_balance"],
        size=g_area / cell if by_area else None,
        min_size=min_area * total_area / cell if by_area else None,
        mass=g_area if by_area else None, lengths=plain, explore=float(params["explore"]),
        stop_rule=params["stop_rule"], one_hierarchy=bool(params["one_hierarchy"]))
    if coarse is not None:
        hier.face_map = coarse.groups
    watch.lap("cuts")
    post = _Postprocess(base, base_area, int(params["refine_rounds"]), 0.0,
                        enabled=bool(params["refine_rounds"]) or coarse is not None,
                        project=groups, partner=prep.partner)
    labels = post(hier.labels())
    watch.lap("refine")
    # The eigensolves are part of "cuts"; report them as their own stage.
    for into, spent in ((watch.wall, hier.solve_seconds[0]), (watch.cpu, hier.solve_seconds[1])):
        into["eigen"] = spent
        into["cuts"] = max(into["cuts"] - spent, 0.0)
    back = prep.partner  # per input face
    return Segmentation(labels=labels, shape_index=si[back], curvedness=(curv * unit)[back],
                        flat=flat[back], hierarchy=hier, preset=preset, params=params,
                        timings=watch.wall, cpu_timings=watch.cpu, postprocess=post,
                        notes=list(prep.notes))


class _Postprocess:
    """Boundary refinement + fragment merging applied to every level read off, on the
    graph the recursion ran on (faces, or polygons); ``project`` maps its nodes to faces."""

    def __init__(self, adjacency, areas, rounds, min_fraction, enabled, project=None,
                 partner=None):
        self.adjacency, self.areas = adjacency, areas
        self.rounds, self.min_fraction, self.enabled = rounds, min_fraction, enabled
        self.project, self.partner = project, partner

    def __call__(self, labels):
        lab = labels
        if self.enabled:
            lab = refine_boundaries(self.adjacency, lab, self.rounds) if self.rounds else lab
            lab = merge_fragments(self.adjacency, lab, self.areas, self.min_fraction)
        if self.project is not None:
            lab = np.asarray(lab)[self.project]
        if self.partner is not None:
            lab = np.asarray(lab)[self.partner]  # working faces -> every input face
        return canonical_labels(lab) if self.project is not None or self.partner is not None \
            else lab
