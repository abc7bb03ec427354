"""Headless pictures of segmented meshes.

pymeshlab cannot render without a display (``save_snapshot`` aborts). With
polyscope (the ``views`` extra) and EGL, :mod:`.polyscope_view` draws every
face; otherwise matplotlib (the ``render`` extra) draws a
``Poly3DCollection`` with per-face colours and Lambert shading from a light
at the camera, from a few view directions.
"""

from __future__ import annotations

import numpy as np

from ..meshlab.meshfile import up_axis_for
from .figure import literal_text, write_figure

__all__ = ["render_views", "DEFAULT_VIEWS", "up_axis_for", "unit_box"]


def unit_box(vertices):
    """The vertices moved and scaled into [-1, 1]^3 (the picture is the same).

    Both backends compute in float32 or multiply coordinates: a mesh at 1e307 came out as
    a blank picture. Dividing by the largest coordinate first cannot overflow.
    """
    v = np.asarray(vertices, np.float64)
    big = float(np.abs(v).max()) if v.size else 0.0
    if not np.isfinite(big) or big == 0.0:
        return v
    v = v / big
    lo, hi = v.min(axis=0), v.max(axis=0)
    half = float((hi - lo).max()) / 2 or 1.0
    return (v - (lo + hi) / 2) / half


#: (elevation, azimuth) in degrees.
DEFAULT_VIEWS = ((10, -60), (10, 30), (10, 120))


def _view_direction(elev, azim, vertical="z"):
    e, a = np.radians(elev), np.radians(azim)
    d = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    # matplotlib rotates its (x, y, z) frame so that ``vertical`` points up.
    return {"z": d, "y": d[[1, 2, 0]], "x": d[[2, 0, 1]]}[vertical]


def render_views(vertices, faces, face_colors, path, views=DEFAULT_VIEWS, size=4.0, title=None,
                 max_faces=400_000, vertical="z", backend="auto"):
    """Draw the mesh from several views into one PNG, written atomically.

    With polyscope installed and an EGL (software OpenGL is enough), the
    views are drawn by polyscope's headless backend: every face, a million
    in seconds. Otherwise matplotlib draws them, from a seeded subset of
    ``max_faces`` faces on larger meshes.

    Returns
    -------
    str, the backend used: "polyscope" or "matplotlib".

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    face_colors : (n_faces, 3) array, RGB in 0..255 (uint8) or 0..1 (float).
    path : str, output PNG.
    views : sequence of (elevation, azimuth) in degrees.
    size : float, inches per view.
    title : str, optional.
    max_faces : int, larger meshes are drawn from a random (seeded) subset of faces.
    vertical : {"x", "y", "z"}, the up axis (the PSB meshes are z-up).
    backend : {"auto", "polyscope", "matplotlib"}
    """
    vertices = unit_box(vertices)
    if backend in ("auto", "polyscope"):
        from . import polyscope_view

        drawn = polyscope_view.render_views_isolated(
            vertices, faces, face_colors, path, azimuths=[a for _, a in views],
            size=int(size * 150), title=title, vertical=vertical)
        if drawn:
            return "polyscope"
        if backend == "polyscope":
            raise ImportError("polyscope with an EGL backend is not available")
    # An explicit Agg canvas: pyplot and matplotlib.use() would change the
    # caller's backend and figure registry.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    col = np.asarray(face_colors, np.float64)
    if col.max() > 1.0:
        col = col / 255.0
    col = col[:, :3]
    if f.shape[0] > max_faces:
        keep = np.sort(np.random.default_rng(0).choice(f.shape[0], max_faces, replace=False))
        f, col = f[keep], col[keep]
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    center = (v.max(axis=0) + v.min(axis=0)) / 2
    radius = (v.max(axis=0) - v.min(axis=0)).max() / 2
    fig = Figure(figsize=(size * len(views), size))
    FigureCanvasAgg(fig)
    for i, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), i + 1, projection="3d")
        d = _view_direction(elev, azim, vertical)
        shade = 0.25 + 0.75 * np.abs(normals @ d)
        # Painter's order: far faces first (matplotlib has no depth buffer).
        order = np.argsort(tri.mean(axis=1) @ d)
        pc = Poly3DCollection(tri[order], facecolors=col[order] * shade[order, None],
                              edgecolors="none", linewidths=0)
        ax.add_collection3d(pc)
        for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), center):
            setlim(c - radius, c + radius)
        ax.set_box_aspect((1, 1, 1), zoom=1.3)
        ax.view_init(elev=elev, azim=azim, vertical_axis=vertical)
        ax.set_axis_off()
    if title:
        fig.suptitle(literal_text(title))
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92 if title else 1, wspace=0)
    write_figure(fig, path)
    return "matplotlib"
