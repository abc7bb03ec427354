"""Closed test meshes with known geometry (numpy only).

Used by the tests, the examples and the scaling benchmark: surfaces of
revolution (spheres joined by thin necks), tori with their analytic
principal curvatures, a height-field saddle and a box (flat sides meeting at
sharp edges, the simplest CAD-like shape).
"""

from __future__ import annotations

import numpy as np

__all__ = ["revolution_mesh", "uv_sphere", "torus", "torus_curvatures", "sphere_chain",
           "midpoint_subdivide",
           "saddle_patch", "box"]


def revolution_mesh(radius, z_min, z_max, n_rings=64, n_around=48):
    """Closed surface of revolution about the z axis with poles at ``z_min``/``z_max``.

    Parameters
    ----------
    radius : callable(z) -> r >= 0, the profile (must vanish at both ends).
    z_min, z_max : float
    n_rings : int, rings of vertices between the poles.
    n_around : int, vertices per ring.

    Returns
    -------
    vertices : (n_rings * n_around + 2, 3) float64 array
    faces : (2 * n_rings * n_around, 3) int64 array, outward (counter-clockwise) orientation.
    """
    t = np.linspace(0.0, np.pi, n_rings + 2)[1:-1]
    z = z_min + (z_max - z_min) * (1 - np.cos(t)) / 2  # denser near the poles
    r = np.asarray(radius(z), np.float64)
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    ring = np.stack([np.outer(r, np.cos(phi)), np.outer(r, np.sin(phi)),
                     np.repeat(z[:, None], n_around, 1)], axis=-1).reshape(-1, 3)
    verts = np.vstack([[0, 0, z_min], ring, [0, 0, z_max]])
    top = verts.shape[0] - 1
    faces = []
    j = np.arange(n_around)
    jn = (j + 1) % n_around
    faces.append(np.stack([np.zeros(n_around, int), 1 + jn, 1 + j], 1))
    for i in range(n_rings - 1):
        a = 1 + i * n_around + j
        b = 1 + i * n_around + jn
        c = 1 + (i + 1) * n_around + j
        d = 1 + (i + 1) * n_around + jn
        faces.append(np.stack([a, b, d], 1))
        faces.append(np.stack([a, d, c], 1))
    last = 1 + (n_rings - 1) * n_around
    faces.append(np.stack([np.full(n_around, top), last + j, last + jn], 1))
    return verts, np.vstack(faces).astype(np.int64)


def uv_sphere(radius=1.0, n_rings=48, n_around=64):
    """Sphere of the given radius as a surface of revolution."""
    return revolution_mesh(lambda z: np.sqrt(np.maximum(radius**2 - z**2, 0.0)),
                           -radius, radius, n_rings, n_around)


def sphere_chain(n_balls=3, ball_radius=1.0, neck_radius=0.3, gap=0.4, n_rings=120,
                 n_around=48, sharpness=12.0):
    """Spheres on the z axis joined by thin necks: ``n_balls`` obvious parts.

    Parameters
    ----------
    n_balls : int
    ball_radius, neck_radius : float
    gap : float, distance between neighbouring spheres' surfaces along the axis.
    sharpness : float, smooth-max sharpness of the union profile.

    Returns
    -------
    vertices, faces : as :func:`revolution_mesh`.
    neck_z : (n_balls - 1,) float array, axial position of each neck's centre.
    """
    step = 2 * ball_radius + gap
    centers = np.arange(n_balls) * step
    centers = centers - centers.mean()
    z_min, z_max = centers[0] - ball_radius, centers[-1] + ball_radius

    def profile(z):
        balls = np.sqrt(np.maximum(ball_radius**2 - (z[:, None] - centers[None]) ** 2, 0.0))
        inner = (z > centers[0]) & (z < centers[-1])
        neck = np.where(inner, neck_radius, 0.0)
        allr = np.concatenate([balls, neck[:, None]], axis=1)
        # Smooth maximum keeps the surface smooth where the neck meets a ball.
        m = allr.max(axis=1, keepdims=True)
        smooth = m[:, 0] + np.log(np.exp(sharpness * (allr - m)).sum(axis=1)) / sharpness
        ends = np.sqrt(np.maximum(ball_radius**2 - (z - np.clip(z, centers[0], centers[-1])) ** 2, 0))
        return np.where(inner, smooth, np.minimum(smooth, ends))

    v, f = revolution_mesh(profile, z_min, z_max, n_rings, n_around)
    return v, f, (centers[:-1] + centers[1:]) / 2


def torus(major=3.0, minor=1.0, n_major=96, n_minor=48):
    """Torus about the z axis, outward orientation.

    Returns
    -------
    vertices : (n_major * n_minor, 3) float64 array
    faces : (2 * n_major * n_minor, 3) int64 array
    angles : (n_major * n_minor, 2) float array, (u around z, v around the tube) per vertex.
    """
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rr = major + minor * np.cos(vv)
    verts = np.stack([rr * np.cos(uu), rr * np.sin(uu), minor * np.sin(vv)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, faces.astype(np.int64), np.stack([uu.ravel(), vv.ravel()], 1)


def torus_curvatures(angles, major=3.0, minor=1.0):
    """Analytic principal curvatures of :func:`torus` (outward normals, convex > 0).

    Returns
    -------
    k1, k2 : (n,) float arrays, ``k1 >= k2``.
    """
    v = angles[:, 1]
    ka = np.full(v.shape, 1.0 / minor)
    kb = np.cos(v) / (major + minor * np.cos(v))
    return np.maximum(ka, kb), np.minimum(ka, kb)


def saddle_patch(n=41, extent=1.0):
    """Height field ``z = x**2 - y**2`` on a square grid (open mesh, boundary garbage).

    Returns
    -------
    vertices : (n * n, 3) float array
    faces : (2 * (n - 1)**2, 3) int array
    """
    x = np.linspace(-extent, extent, n)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    verts = np.stack([xx, yy, xx**2 - yy**2], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b = a + n
    faces = np.concatenate([np.stack([a, b, b + 1], 1), np.stack([a, b + 1, a + 1], 1)])
    return verts, faces.astype(np.int64)


def box(size=(1.0, 1.0, 1.0), n=8):
    """Closed box ``[0, size[0]] x [0, size[1]] x [0, size[2]]``, outward faces.

    Each side is an ``n x n`` grid of rectangles cut into two triangles; the
    sides share their border vertices (welded).

    Returns
    -------
    vertices : (6 n**2 + 2, 3) float array
    faces : (12 n**2, 3) int array
    """
    size = np.asarray(size, np.float64)
    t = np.linspace(0.0, 1.0, n + 1)
    uu, ww = (g.ravel() for g in np.meshgrid(t, t, indexing="ij"))
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = (idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(),
                  idx[:-1, 1:].ravel())
    grid_faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    verts: list = []
    faces: list = []
    for axis in range(3):
        u, w = [x for x in range(3) if x != axis]
        for side in (0.0, 1.0):
            g = np.zeros((uu.size, 3))
            g[:, axis], g[:, u], g[:, w] = side, uu, ww
            # (u, w, axis) is right-handed for axis 0 and 2, left-handed for 1.
            outward = (side == 1.0) != (axis == 1)
            faces.append((grid_faces if outward else grid_faces[:, ::-1]) + len(verts) * uu.size)
            verts.append(g)
    v = np.concatenate(verts) * size
    key = np.round(np.concatenate(verts) * 2 * n).astype(np.int64)  # grid coordinates
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return v[first], inverse.ravel()[np.concatenate(faces)].astype(np.int64)


def midpoint_subdivide(v, f, selected=None):
    """Split the selected faces 1-to-4 at their edge midpoints (the surface is unchanged);
    their unselected neighbours are split 1-to-2 per split edge so the mesh stays conforming.
    Returns the new vertices, faces and each new face's parent face."""
    f = np.asarray(f)
    sel = np.ones(len(f), bool) if selected is None else np.asarray(selected, bool)
    split_edges = {}
    verts = [p for p in np.asarray(v, float)]

    def mid(a, b):
        key = (min(a, b), max(a, b))
        if key not in split_edges:
            split_edges[key] = len(verts)
            verts.append(0.5 * (verts[a] + verts[b]))
        return split_edges[key]

    rows = [tuple(int(x) for x in row) for row in f]
    for i in np.flatnonzero(sel).tolist():
        a, b, c = rows[i]
        mid(a, b), mid(b, c), mid(c, a)
    faces, parent = [], []
    for i, (a, b, c) in enumerate(rows):
        m = [split_edges.get((min(x, y), max(x, y))) for x, y in ((a, b), (b, c), (c, a))]
        if all(x is not None for x in m):
            ab, bc, ca = m
            new = [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        elif any(x is not None for x in m):
            # One split edge (neighbour of the selection): two triangles.
            j = [x is not None for x in m].index(True)
            p, q, r = [(a, b, c), (b, c, a), (c, a, b)][j]
            new = [(p, m[j], r), (m[j], q, r)]
            assert sum(x is not None for x in m) == 1, "test helper: neighbours with 2 split edges"
        else:
            new = [(a, b, c)]
        faces += new
        parent += [i] * len(new)
    return np.array(verts), np.array(faces, np.int64), np.array(parent)
