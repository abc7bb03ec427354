"""A self-contained HTML page to choose the number of parts by looking (plotly; the ``views`` extra).

The page shows the mesh coloured by segment with a slider over the
hierarchy (1 to ``n_levels`` parts, starting at the result, or at K with
``page.html#parts=K``) and a button that downloads the chosen level as a
``.seg`` file. plotly.js is embedded, so the
page works offline; in a notebook, :func:`figure` gives the same view inline
(``figure(...).show()``). Every level is stored in the page (one integer per
face and level): about 40 bytes per face for 20 levels.
"""

from __future__ import annotations

import json

import numpy as np

from ..meshlab import fileio

__all__ = ["figure", "write_html"]


def _colorscale(colors):
    """A stepwise plotly colour scale: value i (of 0..n-1) -> colors[i]."""
    n = len(colors)
    scale = []
    for i, c in enumerate(colors):
        rgb = f"rgb({int(c[0])},{int(c[1])},{int(c[2])})"
        scale += [[i / n, rgb], [(i + 1) / n, rgb]]
    return scale


def figure(vertices, faces, segmentation, title=None, up="z"):
    """The plotly figure: a Mesh3d coloured per face, a slider step per level.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array, the faces ``segmentation`` labels.
    segmentation : Segmentation
    title : str, optional, the mesh's name: the page's title reads
        "{title}: K parts" for the level shown (the result is marked).
    up : {"x", "y", "z"}

    Returns
    -------
    plotly.graph_objects.Figure
    """
    import plotly.graph_objects as go

    from ..meshlab.filter import palette

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    n_levels = segmentation.n_levels
    levels = {k: segmentation.labels_at(k) for k in range(1, n_levels + 1)}
    chosen = segmentation.n_segments
    mesh = go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
                     intensity=levels[chosen], intensitymode="cell",
                     colorscale=_colorscale(palette(n_levels)), cmin=-0.5, cmax=n_levels - 0.5,
                     showscale=False, flatshading=True,
                     lighting=dict(ambient=0.75, diffuse=0.35, specular=0.0, fresnel=0.0),
                     hoverinfo="skip")
    def heading(k):
        if title is None:
            return None
        return f"{title}: {k} part{'s' if k > 1 else ''}" + (" (the result)" if k == chosen else "")

    # "update" steps change the colours and the heading together.
    steps = [dict(method="update", label=str(k),
                  args=[{"intensity": [levels[k].tolist()]}, {"title.text": heading(k)}])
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
    return fig


_SAVE_BUTTON = r"""
(function () {
  var gd = document.getElementById('{plot_id}');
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
        Plotly.update(gd, steps[i].args[0], Object.assign({'sliders[0].active': i},
                                                          steps[i].args[1]));
      }
    }
  }
  button.onclick = function () {
    var slider = gd.layout.sliders[0];
    var step = slider.steps[slider.active];
    var labels = step.args[0].intensity[0];
    if (OWNER !== null) {  // one label per face of the input file (a polygon counts once)
      var perFace = [];
      for (var t = 0; t < OWNER.length; t++) { perFace[OWNER[t]] = labels[t]; }
      labels = perFace;
    }
    var text = labels.join('\n') + '\n';
    var a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([text], {type: 'text/plain'}));
    a.download = STEM + '_' + step.label + '.seg';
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
               face_of_triangle=None):
    """Write the viewer page (plotly.js embedded: works offline), atomically.

    Parameters
    ----------
    vertices, faces, segmentation, title, up : see :func:`figure`.
    path : str, the ``.html`` file.
    stem : str, file name of downloaded levels (``{stem}_{k}.seg``).
    face_of_triangle : (n_triangles,) int array, optional: the input file's face of each
        triangle (a polygon mesh); the saved levels then have one label per input face,
        like every other label file the package writes.
    """
    fig = figure(vertices, faces, segmentation, title=title, up=up)
    owner = None if face_of_triangle is None else np.asarray(face_of_triangle).tolist()
    script = (f"var STEM = {_script_json(stem)}; var OWNER = {_script_json(owner)};"
              + _SAVE_BUTTON)

    def write(tmp):
        fig.write_html(tmp, include_plotlyjs=True, full_html=True, post_script=script,
                       config=dict(displaylogo=False))

    fileio.atomic_write(path, write)
