"""The README's pictures of the two viewers, made headless.

Usage::

    python benchmarks/view_screenshots.py --out benchmarks/results/views [--mesh meshlab_spectral/data/human.ply]

- the HTML page (``meshlab-spectral view MESH page.html``) opened in headless
  Chromium (Debian's ``chromium``) at ``#parts=4`` and ``#parts=15``;
- the desktop viewer (``meshlab-spectral view MESH --desktop``: polyscope
  with the level slider and the save button) drawn by polyscope's EGL backend
  at 6 parts, with its user interface.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))


def chromium_shot(url, png, profile):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        sys.exit("needs Chromium (apt-get install chromium)")
    subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update",
                    f"--user-data-dir={profile}", "--use-gl=swiftshader",
                    "--enable-unsafe-swiftshader", "--window-size=900,700",
                    "--virtual-time-budget=10000", f"--screenshot={png}", url],
                   capture_output=True, timeout=180, check=True)


def polyscope_shot(mesh, png, level):
    import polyscope as ps

    import meshlab_spectral as mls
    from meshlab_spectral.views.polyscope_view import LevelViewer, _camera, _init

    ms = mls.load_meshset(mesh)
    m = ms.current_mesh()
    seg = mls.segment_meshset(ms)
    _init("openGL3_egl")
    ps.set_window_size(900, 700)
    viewer = LevelViewer(m.vertex_matrix(), m.face_matrix(), seg,
                         save_path=os.path.splitext(os.path.basename(mesh))[0] + ".seg")
    viewer.set_level(level)
    ps.set_user_callback(viewer.callback)
    ps.set_up_dir("z_up")
    ps.look_at(*_camera(m.vertex_matrix(), "z", -60.0))
    for _ in range(3):  # let ImGui lay out its windows
        ps.frame_tick()
    ps.screenshot(png, transparent_bg=False, include_UI=True)
    ps.clear_user_callback()
    viewer.close()


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True)
    p.add_argument("--mesh", default=os.path.join(HERE, "..", "meshlab_spectral", "data", "human.ply"))
    a = p.parse_args()
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    cli = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"
    stem = os.path.splitext(os.path.basename(a.mesh))[0]
    with tempfile.TemporaryDirectory() as tmp:
        page = os.path.join(tmp, f"{stem}.html")
        subprocess.run([cli, "view", a.mesh, page, "-q"], check=True)
        for k in (4, 15):
            chromium_shot(f"file://{page}#parts={k}", os.path.join(out, f"{stem}_view_{k}.png"),
                          os.path.join(tmp, f"profile{k}"))
    polyscope_shot(a.mesh, os.path.join(out, f"{stem}_desktop_6.png"), 6)


if __name__ == "__main__":
    main()
