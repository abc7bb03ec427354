"""Polyscope views (the ``views`` extra): a headless renderer and a desktop level chooser.

- :func:`render_views` draws a mesh with per-face colours from a few views
  through polyscope's headless EGL backend (software OpenGL is enough): every
  face is drawn, a million faces in seconds.
- :class:`LevelViewer` / :func:`show` open the mesh with its segmentation in
  polyscope's window: a slider over the hierarchy (1 to ``n_levels`` parts)
  recolours the mesh, "save" writes the chosen level as a ``.seg`` file.

Polyscope is one global viewer per process and fixes its backend at the
first ``init``. So :func:`render_views_isolated` (what ``render`` uses) draws in
a child process, leaving the caller's process without polyscope state; only
when the caller has initialised polyscope itself does it draw there, and then
puts back the up axis, window size and camera it found. Either way this
module removes what it registered when it is done.
"""

from __future__ import annotations

import numpy as np

from ..meshlab import fileio
from .figure import literal_text, write_figure

__all__ = ["available", "render_views", "render_views_isolated", "LevelViewer", "show",
           "DEFAULT_AZIMUTHS"]

#: Azimuths (degrees) of the headless views; elevation 15 degrees.
DEFAULT_AZIMUTHS = (-60, 30, 120)
_NAME = "meshlab_spectral"


def available(backend="openGL3_egl"):
    """Whether polyscope can be initialised with ``backend`` in this process."""
    try:
        import polyscope  # noqa: F401
    except ImportError:
        return False
    try:
        _init(backend)
    except Exception:  # no EGL / display: the caller falls back
        return False
    return True


_STATE: dict = {}


def _init(backend):
    import polyscope as ps

    if "backend" not in _STATE and ps.is_initialized():
        _STATE["backend"] = "the caller's"  # initialised by the caller: draw in it as it is
    if "backend" not in _STATE:
        ps.set_program_name("meshlab-spectral")
        ps.set_verbosity(0)
        ps.set_use_prefs_file(False)
        ps.init(backend) if backend else ps.init()
        import polyscope.imgui as psim

        psim.GetIO().IniFilename = ""  # ImGui would write imgui.ini into the working directory
        _STATE["backend"] = backend
    return ps


def _camera(vertices, up, azimuth, elevation=15.0):
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2 or 1.0
    a, e = np.radians(azimuth), np.radians(elevation)
    d = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])  # z up
    d = {"z": d, "y": d[[1, 2, 0]], "x": d[[2, 0, 1]]}[up]
    return center + 2.6 * radius * d, center


def render_views(vertices, faces, face_colors, path, azimuths=DEFAULT_AZIMUTHS, size=600,
                 title=None, vertical="z"):
    """Draw the mesh from several views into one PNG (polyscope, headless), written atomically.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    face_colors : (n_faces, 3) array, RGB in 0..255 or 0..1.
    path : str, output PNG.
    azimuths : sequence of degrees.
    size : int, pixels per view (square).
    title : str, optional, drawn above the views.
    vertical : {"x", "y", "z"}, the up axis.
    """
    ps = _init("openGL3_egl")
    v = np.asarray(vertices, np.float64)
    col = np.asarray(face_colors, np.float64)[:, :3]
    if col.max() > 1.0:
        col = col / 255.0
    ps.set_window_size(size, size)
    ps.set_ground_plane_mode("none")
    ps.set_up_dir({"x": "x_up", "y": "y_up", "z": "z_up"}[vertical])
    mesh = ps.register_surface_mesh(_NAME, v, np.asarray(faces), smooth_shade=False)
    mesh.add_color_quantity("segments", col, defined_on="faces", enabled=True)
    try:
        shots = []
        for az in azimuths:
            eye, target = _camera(v, vertical, az)
            ps.look_at(tuple(eye), tuple(target))
            shots.append(ps.screenshot_to_buffer(transparent_bg=False)[:, :, :3])
    finally:
        ps.remove_surface_mesh(_NAME)
    image = np.concatenate(shots, axis=1)
    _write_png(image, path, title)


#: The child process of :func:`render_views_isolated`: exit 3 when polyscope has no EGL.
_CHILD = r"""
import json, sys
sys.path[:0] = json.loads(sys.argv[3])
import numpy as np
from meshlab_spectral.views import polyscope_view as pv
if not pv.available():
    sys.exit(3)
data = np.load(sys.argv[1])
kw = json.loads(sys.argv[2])
pv.render_views(data["v"], data["f"], data["c"], kw.pop("path"), **kw)
"""


def render_views_isolated(vertices, faces, face_colors, path, azimuths=DEFAULT_AZIMUTHS, size=600,
                          title=None, vertical="z", timeout=600.0):
    """:func:`render_views` without changing the caller's polyscope state.

    Drawn in a child process, unless polyscope is initialised in this process
    already (by the caller): then here, with the caller's up axis, window size
    and camera put back afterwards.

    Returns
    -------
    bool, False when polyscope or its EGL backend is not available (nothing drawn).
    """
    import sys

    ps = sys.modules.get("polyscope")
    if ps is not None and ps.is_initialized():
        up, window, view = ps.get_up_dir(), ps.get_window_size(), ps.get_view_as_json()
        try:
            render_views(vertices, faces, face_colors, path, azimuths, size, title, vertical)
        finally:
            ps.set_up_dir(up)
            ps.set_window_size(*window)
            ps.set_view_from_json(view)
        return True
    import importlib.util
    import json
    import os
    import subprocess
    import tempfile

    if importlib.util.find_spec("polyscope") is None:
        return False
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "mesh.npz")
        np.savez(data, v=np.asarray(vertices, np.float64), f=np.asarray(faces, np.int64),
                 c=np.asarray(face_colors))
        kw = {"path": os.path.abspath(path), "azimuths": [float(a) for a in azimuths],
              "size": int(size), "title": title, "vertical": vertical}
        r = subprocess.run([sys.executable, "-c", _CHILD, data, json.dumps(kw),
                            json.dumps([os.path.abspath(p) for p in sys.path if p])],
                           capture_output=True, text=True, timeout=timeout, cwd=tmp,
                           stdin=subprocess.DEVNULL)
    if r.returncode == 3:
        return False
    if r.returncode != 0:
        raise RuntimeError(f"the polyscope renderer failed: {r.stderr.strip()[-800:]}")
    return True


def _write_png(image, path, title):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h, w = image.shape[:2]
    top = 40 if title else 0
    fig = Figure(figsize=(w / 100, (h + top) / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, h / (h + top)))
    ax.imshow(image)
    ax.set_axis_off()
    if title:
        fig.text(0.5, 1 - 0.5 * top / (h + top), literal_text(title), ha="center", va="center",
                 fontsize=14)
    write_figure(fig, path)


class LevelViewer:
    """A segmentation in polyscope, with a slider over its hierarchy.

    Parameters
    ----------
    vertices, faces : the mesh (the faces ``segmentation`` labels).
    segmentation : Segmentation
    save_path : str, where "save" writes the chosen level (``.seg``).
    input_labels : callable, optional: labels per triangle -> labels per face of the
        input file (a polygon mesh; ``LoadedMesh.input_labels``), for the saved file.
    """

    def __init__(self, vertices, faces, segmentation, save_path="segmentation.seg",
                 input_labels=None):
        import polyscope as ps

        from ..meshlab.filter import palette

        self.ps = ps
        self.seg = segmentation
        self.save_path = save_path
        self.input_labels = input_labels or (lambda labels: labels)
        self.level = segmentation.n_segments
        self.palette = palette(segmentation.n_levels)
        self.mesh = ps.register_surface_mesh(_NAME, np.asarray(vertices, np.float64),
                                             np.asarray(faces), smooth_shade=False)
        self.saved = None
        self.set_level(self.level)

    def labels(self):
        return self.seg.labels_at(self.level)

    def set_level(self, k):
        """Show the segmentation with ``k`` parts."""
        self.level = int(min(max(k, 1), self.seg.n_levels))
        self.mesh.add_color_quantity("segments", self.palette[self.labels()] / 255.0,
                                     defined_on="faces", enabled=True)

    def save(self):
        """Write the chosen level's labels (one per input face) to ``save_path``."""
        fileio.write_seg(self.input_labels(self.labels()), self.save_path)
        self.saved = self.save_path
        return self.save_path

    def callback(self):
        """polyscope's per-frame UI: the level slider and the save button."""
        import polyscope.imgui as psim

        changed, k = psim.SliderInt("parts", self.level, v_min=1, v_max=self.seg.n_levels)
        if changed:
            self.set_level(k)
        psim.TextUnformatted(f"{self.level} parts (the result: {self.seg.n_segments})")
        if psim.Button(f"save {self.save_path}"):
            self.save()
        if self.saved:
            psim.TextUnformatted(f"saved {self.saved}")

    def close(self):
        self.ps.remove_surface_mesh(_NAME)


def show(vertices, faces, segmentation, save_path="segmentation.seg", input_labels=None):
    """Open the desktop viewer (polyscope's window) and return the level chosen last."""
    ps = _init(None)
    viewer = LevelViewer(vertices, faces, segmentation, save_path, input_labels)
    ps.set_user_callback(viewer.callback)
    try:
        ps.show()
    finally:
        ps.clear_user_callback()
        viewer.close()
    return viewer.level
