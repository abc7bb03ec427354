"""Stages of :func:`~.segmentation.segment`, each a function of arrays (numpy/scipy only).

In the order data flows: :func:`check_request` (the count, curvatures and face
groups checked against the working copy), :func:`.geometry.mesh_geometry` (its own
module: the average radius, links and dihedral angles, which no curvature enters),
:func:`face_signals` (shape index,
curvedness and flatness per face, from the input's curvatures or the surface's
at a fixed scale), :func:`link_weights` (each link's weight and length) and
:func:`similarity_graph` (the dual graph's matrices and volumes),
:func:`cut_hierarchy` (coarsening, then the recursive cuts), :class:`Postprocess`
(the boundary clean-up of every level read off).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from . import consensus as cs
from . import dual_graph as dg
from . import heat
from . import shape_index as shp
from . import surface_scale as ss
from . import weights as wt
from .coarsen import aggregate_graph
from .chunks import index_dtype
from ..errors import ParameterError
from .hierarchy import canonical_labels
from .recursive import recursive_bisection
from .refine import merge_fragments, refine_boundaries
from .reprs import ShortRepr

__all__ = ["check_request", "FaceSignals", "face_signals", "link_weights", "similarity_graph",
           "SimilarityGraph",
           "cut_hierarchy", "Postprocess", "Stopwatch"]


def _edge_bend(field_, vertices, links):
    """Fixed-scale bend (radians, signed) of every EDGE link across its shared edge;
    NaN for links without an edge (their own dihedral angle is used)."""
    out = np.full(links.pairs.shape[0], np.nan)
    edge = links.kind == dg.EDGE
    out[edge] = field_.bend(vertices, links.edges[edge])
    return out


class Stopwatch:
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


def check_request(prep, k1, k2, n_segments, name, face_groups):
    """The request checked against the working copy ``prep``.

    Returns
    -------
    n_segments : int or None
    k1, k2 : (n_working_vertices,) float64 arrays
    face_groups : (n_faces,) int64 array (per working face) or None
    """
    n_faces = prep.faces.shape[0]
    v = prep.vertices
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
    return n_segments, k1, k2, face_groups


@dataclass(frozen=True, repr=False)
class FaceSignals(ShortRepr):
    """Per-face signals of the scaled working mesh.

    Attributes
    ----------
    shape_index : (n_faces,) float64 array, NaN on flat faces.
    curvedness : (n_faces,) float64 array (1 / length of the scaled mesh).
    flat : (n_faces,) bool array.
    scale : float, the mesh's average radius (scaled mesh units).
    total_area : float
    field_at : callable(fraction, concave=False) -> CurvatureField, the surface's
        curvature averaged over ``fraction * sqrt(total_area)`` (cached dihedral angles).
    operator : :class:`.heat.HeatOperator`, the mesh's, shared by every fixed-scale
        field's heat step (its parts are made when first asked).
    """

    shape_index: np.ndarray
    curvedness: np.ndarray
    flat: np.ndarray
    scale: float
    total_area: float
    field_at: Callable
    operator: heat.HeatOperator


def face_signals(v, f, adj, areas, unit, k1, k2, params, scale, theta=None):
    """Shape index, curvedness and flatness per face (:class:`FaceSignals`).

    ``v``: the working vertices scaled by ``unit``; ``k1``, ``k2``: curvatures per
    working vertex in the input's units; ``scale``: the average radius
    (:attr:`.geometry.MeshGeometry.scale`); ``theta``: the graph's dihedral angles
    (:attr:`.geometry.MeshGeometry.theta`, the manifold edges of ``adj`` first, in
    its order) when it has them, else None.
    """

    # Curvatures (1 / length) in the units of the scaled mesh.
    k1, k2 = shp.sort_principal_curvatures(k1 / unit, k2 / unit)
    total_area = float(areas.sum())
    theta_edges = normals = None
    operator = heat.HeatOperator(v, f, areas)  # one operator for every field (built lazily)

    def field_at(fraction, concave=False):
        # The curvature of the surface at a fixed scale (a fraction of
        # sqrt(area)), from every edge's dihedral angle: independent of how the
        # surface is triangulated (see surface_scale). ``concave``: from the
        # concave edges alone, so nearby convex bends cannot cancel a crease.
        nonlocal theta_edges, normals
        if theta_edges is None:
            normals = dg.face_normals(v, f)
            # The graph's links start with adj's manifold edges, in its order: their
            # angles are these (the same normals and centroids), 0.7 s at 2.4M faces.
            theta_edges = (theta[:adj.pairs.shape[0]] if theta is not None
                           else dg.dihedral_angles(v, f, adj, normals=normals))
        angles = np.minimum(theta_edges, 0.0) if concave else theta_edges
        return ss.surface_curvature(v, f, adj.edges, angles, fraction * np.sqrt(total_area),
                                    areas=areas, operator=operator, normals=normals)

    if params["curvature_scale"]:
        field = field_at(params["curvature_scale"])
        fk1, fk2 = field.k1, field.k2
    else:
        fk1, fk2 = shp.face_principal_curvatures(f, k1, k2)
    curv = shp.curvedness(fk1, fk2)
    flat = shp.flat_faces(curv, scale, params["flat_threshold"])
    si = shp.shape_index(fk1, fk2)
    si[flat] = np.nan
    return FaceSignals(shape_index=si, curvedness=curv, flat=flat, scale=scale,
                       total_area=total_area, field_at=field_at, operator=operator)


@dataclass(frozen=True, repr=False)
class SimilarityGraph(ShortRepr):
    """The weighted dual graph the cuts run on.

    Attributes
    ----------
    adjacency : (n_faces, n_faces) csr_matrix, the similarity weights.
    lengths : (n_faces, n_faces) csr_matrix, each link's plain length in the weights' unit.
    volume : (n_faces,) float64 array or None (the weighted degree).
    cell : float, the area of the virtual triangle the lengths are measured in.
    by_area : bool, whether parts weigh their area (``volume="area"``).
    """

    adjacency: sp.csr_matrix
    lengths: sp.csr_matrix
    volume: np.ndarray | None
    cell: float
    by_area: bool


def link_weights(v, f, areas, geometry, signals, params, diameters=None):
    """Per link of ``geometry`` (:class:`.geometry.MeshGeometry`): the similarity weight
    and the plain length, both in the weights' length unit, and what the graph's volumes
    need: ``(weights, lengths, cell, by_area)`` (:func:`similarity_graph`). ``diameters``:
    the shape diameter per working vertex, read by the ``thickness`` option."""
    si, scale, field_at, total_area = (signals.shape_index, signals.scale, signals.field_at,
                                       signals.total_area)

    rule = params["band_rule"]
    links = geometry.links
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
    ramp = params["band_curvedness"]
    strength = (wt.band_strength(signals.curvedness, links.pairs, scale, ramp)
                if ramp is not None and rule != "none" else None)
    w = wt.edge_weights(v, f, links, si, si_rule=None if rule == "none" else rule,
                        band=tuple(params["band"]), band_weight=params["band_weight"],
                        concavity=params["concavity"],
                        edge_length=params["edge_length"], length_unit=length_unit,
                        sharp_angle=params["sharp_angle"], sharp_weight=params["sharp_weight"],
                        sharp_line=params["sharp_line"] * scale,
                        strength=strength, theta=geometry.theta,
                        bend=(_edge_bend(field_at(params["bend_scale"], concave=True), v, links)
                              if params["bend_scale"] else None))
    if params["thickness"]:
        # (Diameters in the input's units: only changes of their log are read.)
        w = w * wt.thickness_factor(v, f, links.pairs, diameters,
                                    params["thickness_scale"] * np.sqrt(total_area),
                                    params["thickness"], areas=areas,
                                    operator=signals.operator)
    # The plain length of every link, in the weights' unit: each split's cut
    # length and crease strength (the mean similarity factor along the cut).
    return w, np.maximum(links.lengths / length_unit, 1e-300), cell, by_area


def similarity_graph(pairs, weights, lengths, areas, cell, by_area):
    """The weighted dual graph (:class:`SimilarityGraph`) on the links ``pairs`` ((n_links,
    2) face ids) from :func:`link_weights`' arrays and values; ``areas``: (n_faces,)."""
    links = dg.FaceLinks(pairs=pairs, lengths=None, kind=None)
    a, plain = _same_pattern(links, [weights, lengths], areas.shape[0])
    volume = 3 * areas / cell if by_area else None  # None: the weighted degree
    return SimilarityGraph(adjacency=a, lengths=plain, volume=volume, cell=cell, by_area=by_area)


def _same_pattern(links, weights, n_faces):
    """:func:`.dual_graph.similarity_matrix` of each weight array, sharing one pair of
    index arrays: one conversion to sparse rows whose entries carry their link's number,
    read back as where each array's weights go. A conversion per array held its own
    row, column and value triples beside the first matrix (at 10M faces the run's peak,
    about 0.9 GB above what the graph keeps)."""
    n_links = links.pairs.shape[0]
    pattern = dg.similarity_matrix(links, np.arange(n_links), n_faces, dtype=index_dtype(n_links))
    if pattern.nnz < 2 * n_links:  # a repeated pair: its sums made as before
        return [dg.similarity_matrix(links, x, n_faces) for x in weights]
    link, indices, indptr, shape = pattern.data, pattern.indices, pattern.indptr, pattern.shape
    del pattern
    return [sp.csr_matrix((np.asarray(x, dtype=np.float64)[link], indices, indptr),
                          shape=shape, copy=False) for x in weights]


def cut_hierarchy(graph_, areas, total_area, n_segments, face_groups, params, seed, progress,
                  watch):
    """Coarsen (when the preset asks) and cut recursively.

    Returns
    -------
    hier : Hierarchy
    base : csr_matrix, the graph of faces (or of face groups) the clean-up runs on.
    base_area : (n,) float array, its node areas.
    groups : (n_faces,) int array of face groups, or None.
    coarse : Coarsening or None.
    """
    a, plain, volume, cell, by_area = (graph_.adjacency, graph_.lengths, graph_.volume,
                                       graph_.cell, graph_.by_area)
    n_faces = a.shape[0]

    # Automatic mode: parts under min_fragment_fraction of the area are not cut
    # off at all (merging them afterwards would change the count of every level).
    # With one hierarchy for every count, both modes share that floor.
    smallest = params["min_fraction"] if n_segments is not None and not params["one_hierarchy"] \
        else max(params["min_fraction"], params["min_fragment_fraction"])
    min_faces = max(int(np.ceil(smallest * n_faces)), 1)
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

    def recurse(graph, g_area, g_volume, lengths, node_faces, count, report=True):
        return recursive_bisection(
            graph, count, area=g_area, volume=g_volume, split_order=params["split_order"],
            n_vectors=int(params["n_vectors"]), solver=params["solver"], seed=seed,
            min_faces=min_faces, max_score=float(params["max_score"]),
            max_segments=int(params["max_segments"]), multi_sweep=bool(params["multi_sweep"]),
            normalize=bool(params["normalize_rows"]),
            progress=progress if report else None, node_faces=node_faces,
            balance=float(params["balance"]),
            forced_score=params["forced_score"], forced_balance=params["forced_balance"],
            size=g_area / cell if by_area else None,
            min_size=min_area * total_area / cell if by_area else None,
            mass=g_area if by_area else None, lengths=lengths, explore=float(params["explore"]),
            stop_rule=params["stop_rule"], one_hierarchy=bool(params["one_hierarchy"]),
            near_tie=float(params["near_tie"]),
            directions=int(params["directions"]), significance=params["significance"],
            max_significance=float(params["max_significance"]),
            rank_exponents=params["rank_exponents"])

    coarse = None
    # Coarsen only when every requested part can still hold many aggregates.
    if params["coarsen"] and n_faces > params["coarsen_above"] \
            and (n_segments is None or n_segments * 10 <= params["coarsen"]):
        vol = np.asarray(base.sum(axis=1)).ravel() if base_volume is None else base_volume
        equal_area = by_area or params["coarsen_by"] == "area"
        runs = int(params["consensus"]) if params["one_hierarchy"] else 1
        runs_of, on_shared = cs.coarsenings(base, vol, base_area, int(params["coarsen"]),
                                            equal_area, runs)

        def on(c, count, probe=False):
            # A probe records no cut lengths (they change no label; aggregating the
            # full-size lengths matrix for each of them was the probes' largest cost).
            m = c.adjacency.shape[0]
            faces = np.bincount(c.groups, weights=base_faces, minlength=m).astype(np.int64)
            ranked = params["split_order"] == "significance"  # (the lengths rank the cuts)
            return recurse(c.adjacency, c.area, c.volume,
                           None if probe and not ranked else aggregate_graph(plain, c.groups, m),
                           faces, count, report=not probe)

        watch.lap("coarsen")
        coarse = runs_of[0] if runs == 1 else cs.consensus_choice(runs_of, on_shared, on)
        hier = on(coarse, n_segments)
    else:
        watch.lap("coarsen")
        hier = recurse(base, base_area, base_volume, plain, base_faces, n_segments)
    if coarse is not None:
        hier.face_map = coarse.groups
    watch.lap("cuts")
    return hier, base, base_area, groups, coarse


class Postprocess:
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
