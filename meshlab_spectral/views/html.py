"""A self-contained HTML page to choose the number of parts by looking (plotly; the ``views`` extra).

The page shows the mesh coloured by segment with a slider over the
hierarchy (1 to ``n_levels`` parts, starting at the result, or at K with
``page.html#parts=K``) and a button that downloads the chosen level as a
``.seg`` file (one label per face of the input). plotly.js is embedded, so
the page works offline; in a notebook, :func:`figure` gives the same view
inline (``figure(...).show()``).

Size: the page stores, for each shown face, its atom (faces with the same
label at every level; one byte for up to 255 atoms) once and, per level, the
label of each atom; the colours of a level are computed in the page. Meshes above
``max_faces`` (200,000) are shown simplified (vertex clustering on a grid,
:func:`display_mesh`: every shown face is an input face with its own label);
the page says so, and the saved levels still have one label per input face.
Arrays go in as binary (base64): ``benchmarks/html_size.py`` measures the page of a
1M-face torus (``benchmarks/results/html_size``).
"""

from __future__ import annotations

import base64
import json

import numpy as np

from ..meshlab import fileio

__all__ = ["figure", "write_html", "display_mesh", "DISPLAY_FACES"]

#: Faces shown in the page at most (more make the page large and the browser slow).
DISPLAY_FACES = 200_000


def _colorscale(colors):
    """A stepwise plotly colour scale: value i (of 0..n-1) -> colors[i]."""
    n = len(colors)
    scale = []
    for i, c in enumerate(colors):
        rgb = f"rgb({int(c[0])},{int(c[1])},{int(c[2])})"
        scale += [[i / n, rgb], [(i + 1) / n, rgb]]
    return scale


def display_mesh(vertices, faces, max_faces=DISPLAY_FACES):
    """A mesh of at most ``max_faces`` faces that looks like the input, for display.

    Vertex clustering on a grid: vertices in one cell become their mean, faces that
    collapse or repeat another are dropped. Each kept face is an input face with its
    corners moved, so it keeps that face's label.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    max_faces : int

    Returns
    -------
    (vertices (m_vertices, 3) float32, faces (m_faces, 3) int32, kept (m_faces,) int64: the
    input face each shown face is).
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if f.shape[0] <= max_faces:
        return v.astype(np.float32), f.astype(np.int32), np.arange(f.shape[0])
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1).sum()
    lo = v.min(axis=0)
    # A surface of area A cut by cells of side h keeps about 2 A / h^2 faces.
    h = np.sqrt(2.0 * area / max_faces) if area > 0 else float(np.ptp(v, axis=0).max()) / 100
    for _ in range(12):
        cell = np.floor((v - lo) / h).astype(np.int64)
        dims = cell.max(axis=0) + 1
        key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]  # one int per cell
        _, vertex_cell, counts = np.unique(key, return_inverse=True, return_counts=True)
        vertex_cell = vertex_cell.ravel()
        g = vertex_cell[f]
        ok = (g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])
        kept = np.flatnonzero(ok)
        tri = np.sort(g[kept], axis=1)
        n_cells = np.int64(counts.size)
        if n_cells < 2 ** 21:  # a sorted corner triple as one int (3 x 21 bits)
            _, first = np.unique((tri[:, 0] * n_cells + tri[:, 1]) * n_cells + tri[:, 2],
                                 return_index=True)
        else:
            _, first = np.unique(tri, axis=0, return_index=True)
        kept = kept[np.sort(first)]
        if kept.size <= max_faces:
            break
        h *= 1.15 * np.sqrt(kept.size / max_faces)
    centers = np.stack([np.bincount(vertex_cell, weights=v[:, i]) / counts for i in range(3)],
                       axis=1)
    used, new_faces = np.unique(g[kept], return_inverse=True)
    return (centers[used].astype(np.float32), new_faces.reshape(-1, 3).astype(np.int32), kept)


def _levels(segmentation):
    """(atom of each face, maps): faces of one atom have the same label at every level,
    and ``maps[k - 1][a]`` is the label at level k of atom a.

    The atoms are the common refinement of all levels: a few more than the finest level's
    parts where a coarser level's boundary was refined on its own.
    """
    atom = np.zeros(segmentation.labels.size, np.int64)
    levels = [np.asarray(segmentation.labels_at(k), np.int64)
              for k in range(1, segmentation.n_levels + 1)]
    for labels in levels:
        atom = _sorted_rank(atom * (int(labels.max()) + 1) + labels)
    first = np.zeros(int(atom.max()) + 1, np.int64)
    first[atom[::-1]] = np.arange(atom.size)[::-1]  # a face of each atom
    return atom, [labels[first] for labels in levels]


def _sorted_rank(keys):
    """``np.unique(keys, return_inverse=True)[1]`` for non-negative int keys, shape (n,).

    Keys of a small range (atoms x labels, here) are ranked by a table instead
    of sorting every face: the same numbers, O(n).
    """
    span = int(keys.max()) + 1 if keys.size else 0
    if span > 4 * keys.size + 65536:
        return np.unique(keys, return_inverse=True)[1].ravel()
    present = np.zeros(span, bool)
    present[keys] = True
    return (np.cumsum(present) - 1)[keys]


def _small_ints(values):
    """The smallest unsigned type that holds ``values``."""
    top = int(values.max()) if values.size else 0
    return values.astype(np.uint8 if top < 256 else np.uint16 if top < 65536 else np.uint32)


def figure(vertices, faces, segmentation, title=None, up="z", max_faces=DISPLAY_FACES,
           level_colours=True):
    """The plotly figure: a Mesh3d coloured per face, a slider step per level.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array, the faces ``segmentation`` labels.
    segmentation : Segmentation
    title : str, optional, the mesh's name: the page's title reads
        "{title}: K parts" for the level shown (the result is marked).
    up : {"x", "y", "z"}
    max_faces : int, larger meshes are shown simplified (:func:`display_mesh`).
    level_colours : bool, put every level's colours in its slider step (a figure that
        works without the page's script, for notebooks); False leaves them to the script
        of :func:`write_html`.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    return _build(vertices, faces, segmentation, title, up, max_faces, level_colours)[0]


def _build(vertices, faces, segmentation, title, up, max_faces, level_colours):
    """(figure, atom of each shown face, atom of each face, level maps)."""
    import plotly.graph_objects as go

    from ..meshlab.filter import palette

    v, f, kept = display_mesh(vertices, faces, max_faces)
    atom, maps = _levels(segmentation)
    shown = atom[kept]
    n_levels = segmentation.n_levels
    chosen = segmentation.n_segments
    mesh = go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
                     intensity=_small_ints(maps[chosen - 1][shown]), intensitymode="cell",
                     colorscale=_colorscale(palette(n_levels)), cmin=-0.5, cmax=n_levels - 0.5,
                     showscale=False, flatshading=True,
                     lighting=dict(ambient=0.75, diffuse=0.35, specular=0.0, fresnel=0.0),
                     hoverinfo="skip")
    n_faces = np.asarray(faces).shape[0]
    note = (f" (shown simplified: {f.shape[0]:,} of {n_faces:,} faces)"
            if f.shape[0] < n_faces else "")

    def heading(k):
        if title is None:
            return None
        return (f"{title}: {k} part{'s' if k > 1 else ''}"
                + (" (the result)" if k == chosen else "") + note)

    # "update" steps change the colours (here or in the page's script) and the heading.
    steps = [dict(method="update", label=str(k),
                  args=[{"intensity": [_small_ints(maps[k - 1][shown])]} if level_colours
                        else {}, {"title.text": heading(k)}])
             for k in range(1, n_levels + 1)]
    fig = go.Figure(mesh)
    fig.update_layout(
        title=heading(chosen), margin=dict(l=0, r=0, t=40 if title else 0, b=0),
        scene=dict(aspectmode="data", xaxis_visible=False, yaxis_visible=False,
                   zaxis_visible=False,
                   camera=dict(up={"x": dict(x=1, y=0, z=0), "y": dict(x=0, y=1, z=0),
                                   "z": dict(x=0, y=0, z=1)}[up],
                               eye={"x": dict(x=1.0, y=2.0, z=2.0), "y": dict(x=2.0, y=1.0, z=2.0),
                                    "z": dict(x=2.0, y=-2.0, z=1.0)}[up])),
        sliders=[dict(active=chosen - 1, currentvalue=dict(prefix="parts: "), steps=steps,
                      pad=dict(t=10, b=10))])
    return fig, shown, atom, maps


_PAGE_SCRIPT = r"""
(function () {
  var gd = document.getElementById('{plot_id}');
  function decode(b64, bytes) {
    var raw = atob(b64), buf = new Uint8Array(raw.length);
    for (var i = 0; i < raw.length; i++) { buf[i] = raw.charCodeAt(i); }
    return bytes === 1 ? buf : bytes === 2 ? new Uint16Array(buf.buffer)
                                           : new Uint32Array(buf.buffer);
  }
  var shown = decode(DATA.shown, DATA.bytes);  // atom of each shown face
  var inputFaces = decode(DATA.input, DATA.bytes);  // atom of each input face
  function labelsOf(parts, level) {
    var map = DATA.maps[level], out = new Array(parts.length);
    for (var t = 0; t < parts.length; t++) { out[t] = map[parts[t]]; }
    return out;
  }
  function showLevel(i) {
    Plotly.restyle(gd, {intensity: [labelsOf(shown, i)]});
  }
  gd.on('plotly_sliderchange', function (e) { showLevel(e.slider.active); });
  var button = document.createElement('button');
  button.id = 'save-seg';
  button.textContent = 'Save this level (.seg)';
  button.style.cssText = 'position:absolute;top:8px;right:8px;z-index:10;font-size:14px';
  gd.parentNode.style.position = 'relative';
  gd.parentNode.appendChild(button);
  // view.html#parts=K opens at K parts (a link to a level).
  var m = /parts=(\d+)/.exec(window.location.hash);
  if (m) {
    var steps = gd.layout.sliders[0].steps;
    for (var i = 0; i < steps.length; i++) {
      if (steps[i].label === m[1]) {
        Plotly.update(gd, {}, Object.assign({'sliders[0].active': i}, steps[i].args[1]));
        showLevel(i);
      }
    }
  }
  button.onclick = function () {
    var slider = gd.layout.sliders[0];
    // One label per face of the input file (a polygon counts once), whatever is shown.
    var text = labelsOf(inputFaces, slider.active).join('\n') + '\n';
    var a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([text], {type: 'text/plain'}));
    a.download = STEM + '_' + slider.steps[slider.active].label + '.seg';
    a.click();
  };
})();
"""


def _script_json(value):
    """JSON for inside an inline <script>: '<', '>' and '&' escaped, so a name like
    '</script><script>...' stays a string and cannot end the script element."""
    return (json.dumps(value).replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("&", "\\u0026"))


def write_html(vertices, faces, segmentation, path, title=None, up="z", stem="segmentation",
               face_of_triangle=None, max_faces=DISPLAY_FACES):
    """Write the viewer page (plotly.js embedded: works offline), atomically.

    Parameters
    ----------
    vertices, faces, segmentation, title, up, max_faces : see :func:`figure`.
    path : str, the ``.html`` file.
    stem : str, file name of downloaded levels (``{stem}_{k}.seg``).
    face_of_triangle : (n_triangles,) int array, optional: the input file's face of each
        triangle (a polygon mesh); the saved levels then have one label per input face,
        like every other label file the package writes.
    """
    fig, shown, atom, maps = _build(vertices, faces, segmentation, title, up, max_faces,
                                      level_colours=False)
    per_input = atom
    if face_of_triangle is not None:
        owner = np.asarray(face_of_triangle, np.int64)
        per_input = np.empty(int(owner.max()) + 1, np.int64)
        per_input[owner] = atom
    dtype = _small_ints(atom).dtype
    data = {"bytes": dtype.itemsize, "maps": [m.tolist() for m in maps],
            "shown": base64.b64encode(shown.astype(dtype).tobytes()).decode("ascii"),
            "input": base64.b64encode(per_input.astype(dtype).tobytes()).decode("ascii")}
    script = f"var STEM = {_script_json(stem)}; var DATA = {_script_json(data)};" + _PAGE_SCRIPT

    def write(tmp):
        fig.write_html(tmp, include_plotlyjs=True, full_html=True, post_script=script,
                       config=dict(displaylogo=False))

    fileio.atomic_write(path, write)
