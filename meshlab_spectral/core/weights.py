"""Stage 2b: the similarity weight of every link of the dual graph.

``paper_weights`` is the published rule: a pair of adjacent faces gets 0.1
when it lies in the hyperbolic band ``0.25 < SI <= 0.5`` and 1 otherwise.
"The shape index of the two adjacent faces" is read as *both* faces in the
band (``band_rule="both"``); ``"either"`` and ``"mean"`` (the mean of the two
shape indices in the band) are available. Flat faces have no shape index and
are never in the band.

``edge_weights`` generalises it for the other presets: the shape-index factor
times an optional concavity factor from the dihedral angle, an optional
shared-edge-length factor (so the cut cost approaches a boundary length) and
sharp CAD creases. ``thickness_factor`` lowers the weight where the
surface's thickness changes (a leg leaving a body).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

if TYPE_CHECKING:
    from .._types import ArrayLike, NDArray


from .dual_graph import EDGE, FaceLinks, HYPERBOLIC_BAND, SPECK, dihedral_angles, manifold_links

__all__ = ["in_band", "paper_weights", "band_strength", "edge_weights", "sharp_creases",
           "thickness_factor"]


def in_band(si: ArrayLike, band: tuple[float, float] = HYPERBOLIC_BAND) -> NDArray[np.bool_]:
    """``band[0] < si <= band[1]``; NaN (flat faces) is never in the band."""
    si = np.asarray(si, np.float64)
    with np.errstate(invalid="ignore"):
        return (si > band[0]) & (si <= band[1])


def paper_weights(si, adjacency, band=HYPERBOLIC_BAND, rule="both", low=0.1, high=1.0,
                  strength=None):
    """The published similarity: ``low`` for a pair in the hyperbolic band, else ``high``.

    Parameters
    ----------
    si : (n_faces,) float array, shape index with NaN on flat faces.
    adjacency : FaceAdjacency, FaceLinks or an (n_pairs, 2) array of face pairs.
    band : (float, float), the half-open band ``(lo, hi]``.
    rule : {"both", "either", "mean"}
        How the two faces' shape indices are read (see module doc).
    low, high : float
    strength : (n_pairs,) float array in [0, 1], optional
        How fully each pair in the band takes ``low``: its weight is
        ``high * (low / high) ** strength`` (1 everywhere: the paper).

    Returns
    -------
    (n_pairs,) float64 array of weights.
    """
    pairs = adjacency.pairs if hasattr(adjacency, "pairs") else np.asarray(adjacency)
    p, q = pairs[:, 0], pairs[:, 1]
    if rule == "both":
        hyper = in_band(si[p], band) & in_band(si[q], band)
    elif rule == "either":
        hyper = in_band(si[p], band) | in_band(si[q], band)
    elif rule == "mean":
        hyper = in_band(0.5 * (si[p] + si[q]), band)
    else:
        raise ValueError(f"band_rule must be 'both', 'either' or 'mean', got {rule!r}")
    if strength is None:
        return np.where(hyper, low, high).astype(np.float64)
    return np.where(hyper, high * (low / high) ** np.asarray(strength, np.float64), high)


def band_strength(curvedness, pairs, scale, ramp):
    """How saddle-like a link's pair is, from its curvedness: a ramp in [0, 1].

    A neck where two parts meet is a strongly curved saddle; a wrinkle or a shallow
    dent on a part's surface is a weakly curved one (measured on the development
    models at a fixed surface scale: curvedness x average radius about 4-5 on the
    people's boundaries in the band, 1-3 elsewhere in the band).

    Parameters
    ----------
    curvedness : (n_faces,) float array, 1 / length.
    pairs : (n_links, 2) int array of face pairs.
    scale : float, the surface's average radius (length), so ``curvedness * scale``
        does not depend on the model's size.
    ramp : (lo, hi), in curvedness x average radius: 0 at or below ``lo``, 1 at or
        above ``hi`` (linear between) for the geometric mean of the pair's two values.

    Returns
    -------
    (n_links,) float64 array in [0, 1].
    """
    lo, hi = ramp
    c = np.sqrt(curvedness[pairs[:, 0]] * curvedness[pairs[:, 1]]) * scale
    return np.clip((c - lo) / (hi - lo), 0.0, 1.0)


def thickness_factor(vertices, faces, pairs, thickness, radius, strength, areas=None,
                     operator=None):
    """How little the surface's thickness changes across each link: a factor in (0, 1].

    Where a leg, an arm or a handle leaves a body the surface's thickness (its shape
    diameter, the length of rays cast inwards) changes by a large factor over a short
    distance, whether or not a crease marks the place; along a part it stays about the
    same. The log of the thickness is averaged over ``radius`` (one heat step,
    :func:`.heat.heat_step`), so the measure is the surface's at a fixed scale, not the
    triangles'; a link's factor is ``exp(-strength * g)`` with ``g`` the change of that
    field across the link per unit distance times ``radius`` (dimensionless: the change
    over a radius, e.g. 0.7 where a leg 6x thinner than its body leaves it over 2.5
    radii). Floored at 1e-3 so that no link is cut off.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    pairs : (n_links, 2) int array of face pairs.
    thickness : (n_vertices,) float array, the shape diameter (length); values that
        are not finite or not positive (rays that found no opposite side) are missing:
        the average is over the known ones (none known: 1 everywhere); values below 5 %
        of the known ones' median are read as 5 % of it.
    radius : float > 0, the averaging radius (length).
    strength : float >= 0; 0 gives 1 everywhere.
    areas : (n_faces,) float array, optional.
    operator : :class:`.heat.HeatOperator`, optional, the mesh's, shared with other fields.

    Returns
    -------
    (n_links,) float64 array.
    """
    from .heat import heat_step, vertex_areas

    pairs = np.asarray(pairs).reshape(-1, 2)
    if strength == 0 or pairs.shape[0] == 0:
        return np.ones(pairs.shape[0])
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    s = np.asarray(thickness, np.float64)
    ok = np.isfinite(s) & (s > 0)
    if not ok.any():
        return np.ones(pairs.shape[0])
    floor = 0.05 * float(np.median(s[ok]))
    log_s = np.log(np.maximum(np.where(ok, s, floor), floor))
    mass = vertex_areas(v, f, areas)
    if np.all(ok | (mass <= 0)):  # (unreferenced vertices have none, and no weight)
        field = heat_step(v, f, (mass * log_s)[:, None], radius, areas=areas,
                          operator=operator)[:, 0]
    else:
        # Missing diameters (rays that left through a hole of an open scan) are not thin
        # places: average the known ones alone (a normalised heat step: the known values'
        # mass diffused beside them), so a hole makes no boundary.
        known = mass * ok
        both = heat_step(v, f, np.stack([known * log_s, known], axis=1), radius,
                         areas=areas, operator=operator)
        reached = both[:, 1] > 1e-9
        field = np.where(reached, both[:, 0] / np.where(reached, both[:, 1], 1.0),
                         float(np.average(log_s[ok], weights=mass[ok] + 1e-300)))
    per_face = field[f].mean(axis=1)
    centre = v[f].mean(axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(centre[i] - centre[j], axis=1)
    change = np.abs(per_face[i] - per_face[j]) / np.maximum(gap, 1e-12 * radius) * radius
    return np.maximum(np.exp(-float(strength) * change), 1e-3)


def edge_weights(vertices, faces, adjacency, si, *, si_rule="both", band=HYPERBOLIC_BAND,
                 band_weight=0.1, concavity=0.0, edge_length=False,
                 normals=None, length_unit=None, sharp_angle=0.0, sharp_weight=1.0,
                 sharp_line=0.0, bend=None, strength=None, theta=None):
    """Similarity weights of the presets: shape-index factor x concavity x length.

    Parameters
    ----------
    vertices, faces, si : as in :func:`paper_weights`.
    adjacency : FaceAdjacency (its manifold edges) or FaceLinks (with
        non-manifold fans, proximity and speck links, see :func:`face_links`).
    si_rule : {"both", "either", "mean", None}
        Shape-index rule; ``None`` switches the paper's factor off.
    band_weight : float, the factor for pairs in the band (the paper's 0.1).
    concavity : float >= 0
        Strength of the dihedral factor ``exp(-concavity * theta / pi)`` on
        concave edges of exterior angle ``theta``; 0 switches it off.
    edge_length : bool
        Multiply by the shared edge's length divided by ``length_unit``, so a
        cut's cost is its boundary length.
    normals : (n_faces, 3) float array, optional
    length_unit : float, optional; the mean edge length by default (which
        depends on the triangle count), e.g. the average radius instead.
    sharp_angle : float, degrees; a manifold edge whose dihedral angle
        (convex or concave) is at least this while every other edge of its two
        faces that bends less than this bends less than a third as much is a
        sharp crease (CAD-like geometry: smooth or flat patches meeting at an
        edge, two such edges at a corner; a coarsely sampled curve bends its
        neighbouring edges alike), and its weight is multiplied by
        ``sharp_weight``. 0 switches it off.
    sharp_line : float, same units as the vertices; only creases on a line of
        sharp edges at least this long count (a CAD feature line; the isolated
        bent edges of a coarse organic mesh do not). 0: every sharp edge.

    strength : (n_pairs,) float array in [0, 1], optional, how fully each pair in the
        band takes ``band_weight`` (:func:`band_strength`, :func:`paper_weights`).
    bend : (n_pairs,) float array, optional: a signed bend (radians) per link,
        e.g. the fixed-scale concave :meth:`~.surface_scale.CurvatureField.bend`;
        the concavity factor then reads the smaller (more
        concave) of it and the dihedral angle; NaN entries: the dihedral angle.
    theta : (n_pairs,) float array, optional: the links' :func:`dihedral_angles` when
        the caller has them already (computed here when needed otherwise).

    Returns
    -------
    (n_pairs,) float64 array, all > 0.
    """
    links = adjacency if isinstance(adjacency, FaceLinks) else manifold_links(vertices, adjacency)
    if si_rule is None:
        w = np.ones(links.pairs.shape[0])
    else:
        w = paper_weights(si, links, band=band, rule=si_rule, low=band_weight, high=1.0,
                          strength=strength)
    if concavity:
        if theta is None:
            theta = dihedral_angles(vertices, faces, links, normals=normals)
        # The more concave of the edge's own angle and the given bend: a crease
        # on one sharp edge and the same crease spread over many small edges
        # both count (NaN: no bend for that link).
        bent = theta if bend is None else np.fmin(theta, bend)
        scale = np.where(bent < 0, concavity, 0.0)  # convex edges keep their weight
        w = w * np.exp(-scale * np.abs(bent) / np.pi)
    if sharp_angle:
        sharp = sharp_creases(vertices, faces, links, np.radians(sharp_angle), normals=normals,
                              min_length=sharp_line, theta=theta)
        w = np.where(sharp, w * sharp_weight, w)
    # A speck is held by its nearest component whatever the geometry between them.
    w = np.where(links.kind == SPECK, 1.0, w)
    if edge_length:
        assert links.lengths is not None and links.kind is not None
        if length_unit is None:
            edge = links.kind == EDGE
            length_unit = links.lengths[edge].mean() if edge.any() else 1.0
        w = w * (links.lengths / length_unit)
    # Strictly positive weights keep the graph's connectivity intact.
    return np.maximum(w, 1e-12)


def sharp_creases(vertices, faces, links, min_angle, ratio=3.0, normals=None, min_length=0.0,
                  theta=None):
    """Manifold edges that are sharp creases: bent at least ``min_angle`` (radians,
    either sign) and ``ratio`` times more than any other edge of their two faces
    that is bent less than ``min_angle`` (two creases may meet at a corner),
    and, if ``min_length`` > 0, on a line of such edges (joined at shared vertices)
    at least ``min_length`` long (same units as the vertices). ``theta``: the
    links' :func:`dihedral_angles` when the caller has them already.

    Returns
    -------
    (n_links,) bool array.
    """
    if theta is None:
        theta = dihedral_angles(vertices, faces, links, normals=normals)
    theta = np.abs(theta)
    edge = links.kind == EDGE
    # For each face, the most bent of its other edges that are not sharp
    # candidates themselves (bent less than min_angle): every edge of a coarsely
    # sampled curve bends alike, while a box corner's triangle has two sharp
    # edges meeting and one flat one.
    ids = np.flatnonzero(edge)
    ends = np.concatenate([links.pairs[ids, 0], links.pairs[ids, 1]])
    vals = np.concatenate([theta[ids], theta[ids]])
    link = np.concatenate([ids, ids])
    soft = np.where(vals < min_angle, vals, 0.0)
    face_max = np.zeros(len(faces))
    np.maximum.at(face_max, ends, soft)
    # The face's largest soft bend, unless that is this very edge: then the next one.
    order = np.lexsort((-soft, ends))
    e, sv, lk = ends[order], soft[order], link[order]
    first = np.ones(order.size, bool)
    first[1:] = e[1:] != e[:-1]
    start = np.flatnonzero(first)
    count = np.diff(np.append(start, order.size))
    group = np.repeat(np.arange(start.size), count)
    second = np.where(count > 1, sv[np.minimum(start + 1, order.size - 1)], 0.0)[group]
    others = np.where(first, second, face_max[e])
    other = np.zeros(links.pairs.shape[0])
    np.maximum.at(other, lk, others)
    sharp = edge & (theta >= min_angle) & (theta >= ratio * other)
    if min_length > 0 and sharp.any():
        sharp &= _crease_line_length(links, sharp, len(vertices)) >= min_length
    return sharp


def _crease_line_length(links, sharp, n_vertices):
    """For each link, the total length of the line of ``sharp`` (EDGE) links it is
    on (their edges joined where they share a mesh vertex); 0 off the line."""
    from scipy.sparse.csgraph import connected_components

    idx = np.flatnonzero(sharp)
    ends = links.edges[idx]
    g = sp.coo_matrix((np.ones(len(ends)), (ends[:, 0], ends[:, 1])),
                      shape=(n_vertices, n_vertices))
    _, comp = connected_components(g, directed=False)
    line = comp[ends[:, 0]]
    total = np.bincount(line, weights=links.lengths[idx], minlength=comp.max() + 1)
    out = np.zeros(links.pairs.shape[0])
    out[idx] = total[line]
    return out
