"""Choosing the number of parts by looking: the HTML page, the polyscope viewer, the renderer."""

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import hue_matches

CLI = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def hue_pixels(png, rgb, tol=0.04):
    """Pixels of colour ``rgb`` (0..255) up to a shading factor."""
    import matplotlib.image

    img = matplotlib.image.imread(str(png))[:, :, :3].reshape(-1, 3).astype(float)
    target = np.asarray(rgb, float) / 255.0
    scale = (img @ target) / (target @ target)
    near = np.linalg.norm(img - scale[:, None] * target, axis=1) < tol
    return int((near & (scale > 0.25) & (img.max(axis=1) < 0.97)).sum())


@pytest.fixture(scope="module")
def chain_mesh(tmp_path_factory):
    """Three balls in a row along z: every part visible from the side."""
    import pymeshlab

    from meshlab_spectral.testing import synthetic

    v, f, _ = synthetic.sphere_chain(3, n_rings=90, n_around=36)
    path = tmp_path_factory.mktemp("views") / "chain.ply"
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
    ms.save_current_mesh(str(path))
    return path


def shoot(url, png, tmp):
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", f"--user-data-dir={tmp}",
                    "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                    "--window-size=900,800", "--virtual-time-budget=10000",
                    f"--screenshot={png}", url], capture_output=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium")
def test_html_page_shows_the_chosen_level_at_two_slider_positions(chain_mesh, tmp_path):
    pytest.importorskip("plotly")
    from meshlab_spectral.meshlab.filter import palette

    page = tmp_path / "chain.html"
    r = subprocess.run([CLI, "view", str(chain_mesh), str(page), "-k", "3", "-q"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    html = page.read_text()
    # self-contained: plotly.js is inline, nothing is fetched
    assert not re.search(r'<script[^>]+src="https?://', html) and "Plotly.newPlot" in html
    pal = palette(3)
    for k in (1, 3):
        png = tmp_path / f"shot{k}.png"
        shoot(f"file://{page}#parts={k}", png, tmp_path / f"profile{k}")
        seen = [hue_pixels(png, c) for c in pal]
        assert sum(n > 500 for n in seen) == k, (k, seen)
    # The heading names the level shown, not the result's count.
    dom = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                          f"--user-data-dir={tmp_path / 'profile_dom'}", "--use-gl=swiftshader",
                          "--enable-unsafe-swiftshader", "--virtual-time-budget=10000",
                          "--dump-dom", f"file://{page}#parts=1"],
                         capture_output=True, text=True, timeout=120).stdout
    titles = re.findall(r'class="gtitle"[^>]*>([^<]*)<', dom)
    assert titles == ["chain.ply: 1 part"], titles


def test_polyscope_level_viewer_on_the_mock_backend(chain_mesh, tmp_path):
    pytest.importorskip("polyscope")
    code = f"""
import numpy as np, polyscope as ps
import meshlab_spectral as mls
from meshlab_spectral.views.polyscope_view import LevelViewer
from meshlab_spectral.meshlab.fileio import read_seg
ps.set_use_prefs_file(False)
ps.init("openGL_mock")
ms = mls.load_meshset({str(chain_mesh)!r}); m = ms.current_mesh()
seg = mls.segment_meshset(ms, 3)
viewer = LevelViewer(m.vertex_matrix(), m.face_matrix(), seg, save_path={str(tmp_path / 'level.seg')!r})
viewer.set_level(2)
saved = read_seg(viewer.save(), len(seg.labels))
assert np.array_equal(saved, seg.labels_at(2))
viewer.set_level(99)   # clamped to the deepest level
assert viewer.level == seg.n_levels
ps.set_user_callback(viewer.callback)
ps.frame_tick()        # the callback draws its slider and button
print("ok", seg.n_levels)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].split()[0] == "ok"


def test_render_draws_every_face_with_polyscope(chain_mesh, tmp_path):
    pytest.importorskip("polyscope")
    from meshlab_spectral.meshlab.filter import palette
    from meshlab_spectral.views import polyscope_view

    code = ("from meshlab_spectral.views import polyscope_view as p\n"
            "print(p.available())")
    ok = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    if "True" not in ok:
        pytest.skip("no EGL for polyscope here")
    seg = tmp_path / "seg.ply"
    assert subprocess.run([CLI, "segment", str(chain_mesh), str(seg), "-k", "3", "-q"]).returncode == 0
    png = tmp_path / "r.png"
    r = subprocess.run([CLI, "render", str(seg), str(png), "-v"], capture_output=True, text=True,
                       cwd=tmp_path)
    assert r.returncode == 0 and "drawn with polyscope" in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".ini")) == []
    seen = [hue_matches(png, c) for c in palette(4)]
    assert min(seen[:3]) > 500 and seen[3] < 50, seen


def test_render_without_polyscope_draws_with_matplotlib_and_leaves_the_backend(chain_mesh, tmp_path):
    # The fallback: an explicit Agg canvas, every segment's colour visible, and
    # the caller's matplotlib backend and figure registry as they were.
    matplotlib = pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    import meshlab_spectral as mls
    from meshlab_spectral.meshlab.filter import palette
    from meshlab_spectral.views.render import render_views

    ms = mls.load_meshset(str(chain_mesh))
    m = ms.current_mesh()
    seg = mls.segment_meshset(ms, 3)
    before = matplotlib.get_backend(), plt.get_fignums()
    png = tmp_path / "r.png"
    how = render_views(m.vertex_matrix(), m.face_matrix(), palette(3)[seg.labels], str(png),
                       title="chain", backend="matplotlib")
    assert how == "matplotlib"
    assert (matplotlib.get_backend(), plt.get_fignums()) == before
    seen = [hue_matches(png, c) for c in palette(4)]
    assert min(seen[:3]) > 200 and seen[3] < 50, seen


def test_a_hostile_name_cannot_break_out_of_the_page_script(chain_mesh, tmp_path):
    # A file named like '</script><script>...' must stay a string in the page:
    # no second script element, and the title text is kept (escaped).
    pytest.importorskip("plotly")
    from meshlab_spectral.core.segmentation import segment
    from meshlab_spectral.views.html import write_html

    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(chain_mesh))
    v, f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    seg = segment(v, f, np.zeros(len(v)), np.zeros(len(v)), 2)
    evil = "</script><script>document.title='owned'</script><!--"
    page = tmp_path / "p.html"
    write_html(v, f, seg, str(page), title=evil, stem=evil)
    html = page.read_text()
    assert evil not in html
    n_scripts = len(re.findall(r"<script", html, flags=re.I))
    plain = tmp_path / "q.html"
    write_html(v, f, seg, str(plain), title="chain", stem="chain")
    assert n_scripts == len(re.findall(r"<script", plain.read_text(), flags=re.I))


def test_a_mesh_at_1e307_is_drawn_and_a_dollar_title_is_text(chain_mesh, tmp_path):
    # Scaled by 1e307 the picture came out blank (exit 0); a title '$\frac{$' was parsed as
    # mathtext and ended in an internal error after the whole segmentation.
    pytest.importorskip("matplotlib")
    import meshlab_spectral as mls
    from meshlab_spectral.meshlab.filter import palette
    from meshlab_spectral.views.render import render_views

    ms = mls.load_meshset(str(chain_mesh))
    m = ms.current_mesh()
    labels = mls.segment_meshset(ms, 3).labels
    png = tmp_path / "big.png"
    render_views(m.vertex_matrix() * 1e307, m.face_matrix(), palette(3)[labels], str(png),
                 title=r"$\frac{$ 100$", backend="matplotlib")
    seen = [hue_matches(png, c) for c in palette(3)]
    assert min(seen) > 200, seen


def test_render_and_view_refuse_what_they_cannot_do_before_any_work(tmp_path):
    # Checked before the input is even read: with a missing input, the message is about
    # the picture or the display, not the input (it used to come after the segmentation).
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    for args, needle in ((["render", "missing.ply", "out", "--segment"], "no extension"),
                         (["render", "missing.ply", "out.txt", "--segment"],
                          "'txt' is not a picture format"),
                         (["view", "missing.ply", "--desktop"], "needs a display")):
        r = subprocess.run([CLI, *args], capture_output=True, text=True, cwd=tmp_path, env=env)
        assert r.returncode == 2 and needle in r.stderr and "internal error" not in r.stderr, \
            (args, r.stderr)
    assert list(tmp_path.iterdir()) == []


_PAGE_HARNESS = """
const fs = require('fs');
const [script, stepsJson, active] = [fs.readFileSync(process.argv[2], 'utf8'),
                                     fs.readFileSync(process.argv[3], 'utf8'), +process.argv[4]];
let saved = null, name = null;
const button = {style: {}};
const anchor = {click() {}};
const gd = {layout: {sliders: [{active: active, steps: JSON.parse(stepsJson)}]},
            parentNode: {style: {}, appendChild() {}}, on() {}};
global.document = {getElementById: () => gd,
                   createElement: (t) => (t === 'button' ? button : anchor)};
global.window = {location: {hash: ''}};
global.Plotly = {update() {}, restyle() {}};
global.Blob = function (parts) { this.text = parts.join(''); };
global.URL = {createObjectURL: (b) => { saved = b.text; return 'blob:x'; }};
eval(script);
button.onclick();
process.stdout.write(JSON.stringify({name: anchor.download, text: saved}));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's script")
def test_the_pages_save_button_writes_one_label_per_input_face(tmp_path):
    # For a polygon mesh the page saved one label per triangle while the .seg and --json
    # counted polygons; the page's own script is run here (node, a stub DOM).
    pytest.importorskip("plotly")
    import json

    import meshlab_spectral as mls
    from meshlab_spectral.meshlab.io import load_mesh_file
    from meshlab_spectral.views.html import figure, write_html

    v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    q = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    (tmp_path / "cube.obj").write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                                       + "".join("f " + " ".join(str(i + 1) for i in f) + "\n"
                                                 for f in q))
    lm = load_mesh_file(str(tmp_path / "cube.obj"))
    m = lm.meshset.current_mesh()
    seg = mls.segment_meshset(lm.meshset, 3, face_groups=lm.face_of_triangle)
    page = tmp_path / "cube.html"
    write_html(m.vertex_matrix(), m.face_matrix(), seg, str(page), stem="cube",
               face_of_triangle=lm.face_of_triangle)
    html = page.read_text()
    start = html.index("var STEM =")
    script = html[start:html.index("})();", start) + len("})();")]
    (tmp_path / "script.js").write_text(script)
    steps = figure(m.vertex_matrix(), m.face_matrix(), seg, level_colours=False
                   ).to_plotly_json()["layout"]["sliders"][0]["steps"]
    (tmp_path / "steps.json").write_text(json.dumps(steps))
    (tmp_path / "harness.js").write_text(_PAGE_HARNESS)
    for k in (2, 3):
        out = subprocess.run(["node", str(tmp_path / "harness.js"), str(tmp_path / "script.js"),
                              str(tmp_path / "steps.json"), str(k - 1)],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        got = json.loads(out.stdout)
        assert got["name"] == f"cube_{k}.seg"
        labels = [int(x) for x in got["text"].split()]
        assert labels == lm.input_labels(seg.labels_at(k)).tolist() and len(labels) == 6


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's script")
def test_a_big_mesh_is_shown_simplified_and_saved_per_input_face(chain_mesh, tmp_path):
    # A 1.1M-face page was 69 MB: big meshes are shown simplified (each shown face an input
    # face with its label), the page says so, and the saved level still has every face.
    pytest.importorskip("plotly")
    import json

    import meshlab_spectral as mls
    from meshlab_spectral.views.html import display_mesh, figure, write_html

    ms = mls.load_meshset(str(chain_mesh))
    m = ms.current_mesh()
    v, f = m.vertex_matrix(), m.face_matrix()
    seg = mls.segment_meshset(ms, 3)
    dv, df, kept = display_mesh(v, f, max_faces=1500)
    assert df.shape[0] <= 1500 < f.shape[0] and np.unique(kept).size == kept.size
    # it looks like the input: the same extent and nearly the same area
    def area(vv, ff):
        return 0.5 * np.linalg.norm(np.cross(vv[ff[:, 1]] - vv[ff[:, 0]],
                                             vv[ff[:, 2]] - vv[ff[:, 0]]), axis=1).sum()

    assert abs(area(dv.astype(float), df) / area(v, f) - 1) < 0.1
    assert np.allclose(np.ptp(dv, axis=0), np.ptp(v, axis=0), rtol=0.1)
    page = tmp_path / "big.html"
    write_html(v, f, seg, str(page), title="chain", stem="chain", max_faces=1500)
    html = page.read_text()
    assert f"shown simplified: {df.shape[0]:,} of {f.shape[0]:,} faces" in html
    start = html.index("var STEM =")
    (tmp_path / "script.js").write_text(html[start:html.index("})();", start) + len("})();")])
    steps = figure(v, f, seg, level_colours=False, max_faces=1500).to_plotly_json()[
        "layout"]["sliders"][0]["steps"]
    (tmp_path / "steps.json").write_text(json.dumps(steps))
    (tmp_path / "harness.js").write_text(_PAGE_HARNESS)
    out = subprocess.run(["node", str(tmp_path / "harness.js"), str(tmp_path / "script.js"),
                          str(tmp_path / "steps.json"), "1"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    labels = [int(x) for x in json.loads(out.stdout)["text"].split()]
    assert labels == seg.labels_at(2).tolist()


_CALLER_POLYSCOPE = r"""
import sys, json
import numpy as np, polyscope as ps
from meshlab_spectral.views.render import render_views
v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]); f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
colors = np.array([[255, 0, 0]] * 4)
if sys.argv[2] == "caller":
    ps.set_use_prefs_file(False)
    ps.init("openGL3_egl")
    ps.set_up_dir("x_up"); ps.set_window_size(640, 480)
    ps.look_at((3.0, 1.0, 2.0), (0.0, 0.0, 0.0))
    before = (ps.get_up_dir(), ps.get_window_size(), ps.get_view_as_json())
how = render_views(v, f, colors, sys.argv[1], title="t")
if sys.argv[2] == "caller":
    after = (ps.get_up_dir(), ps.get_window_size(), ps.get_view_as_json())
    vb, va = json.loads(before[2]), json.loads(after[2])
    same_view = vb.keys() == va.keys() and all(
        np.allclose(vb[k], va[k], atol=1e-5) if not isinstance(vb[k], str) else vb[k] == va[k]
        for k in vb)  # the camera's centre comes back up to float rounding
    print(json.dumps([how, before[:2] == after[:2] and same_view]))
else:
    print(json.dumps([how, "polyscope" in sys.modules and ps.is_initialized()]))
"""


@pytest.mark.parametrize("who", ["nobody", "caller"])
def test_rendering_leaves_the_callers_polyscope_as_it_was(tmp_path, who):
    # render_views initialised polyscope (EGL) in the caller's process and left its up
    # axis, window size and camera changed (a later show() then hung).
    pytest.importorskip("polyscope")
    ok = subprocess.run([sys.executable, "-c", "from meshlab_spectral.views import polyscope_view "
                         "as p; print(p.available())"], capture_output=True, text=True).stdout
    if "True" not in ok:
        pytest.skip("no EGL for polyscope here")
    png = tmp_path / "r.png"
    r = subprocess.run([sys.executable, "-c", _CALLER_POLYSCOPE, str(png), who],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    how, state = json.loads(r.stdout.strip().splitlines()[-1])
    assert how == "polyscope" and png.stat().st_size > 0
    # nobody: polyscope was never initialised in the caller's process (drawn in a child);
    # caller: its up axis, window size and camera are what they were.
    assert state is (who == "caller")


def test_the_pages_atoms_give_back_every_level_of_the_segmentation(chain_mesh):
    # Oracle: labels_at(k) itself; the page stores each face's atom and per-level tables.
    import meshlab_spectral as mls
    from meshlab_spectral.views import html

    seg = mls.segment_meshset(mls.load_meshset(str(chain_mesh)), 5)
    atom, maps = html._levels(seg)
    assert len(maps) == seg.n_levels
    for k in range(1, seg.n_levels + 1):
        assert np.array_equal(maps[k - 1][atom], seg.labels_at(k))
    keys = np.random.default_rng(0).integers(0, 60, 400)
    for ks in (keys, keys * 2**36):  # a small range (the table) and a wide one (a sort)
        assert np.array_equal(html._sorted_rank(ks), np.unique(ks, return_inverse=True)[1])
