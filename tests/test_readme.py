"""The README: its Python example runs as written, it stays short, its links resolve."""

import os
import re
import subprocess
import sys

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_readme_python_example_runs(tmp_path):
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    block = re.search(r"## Python\n\n```python\n(.*?)```", text, re.S).group(1)
    # The example names the bundled sample by its path in a checkout.
    os.symlink(os.path.abspath(os.path.join(ROOT, "meshlab_spectral")), tmp_path / "meshlab_spectral")
    code = block + "\nprint(res.segmentation.n_segments, seg.n_segments, len(seg.labels))\n"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["15", "6", "9408"]
    assert (tmp_path / "human-segmented.ply").stat().st_size > 0


def test_readme_is_short_and_every_relative_link_resolves():
    # The README is for a user (at most 200 lines, both commands first); everything else is
    # in docs/, and a link or picture that points nowhere is a broken promise.
    readme = os.path.join(ROOT, "README.md")
    text = open(readme, encoding="utf-8").read()
    assert len(text.splitlines()) <= 200
    first = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    assert "meshlab-spectral segment" in first and "python -m pytest -q" in first
    pages = [readme] + [os.path.join(ROOT, "docs", p) for p in os.listdir(os.path.join(ROOT, "docs"))]
    for page in pages:
        body = open(page, encoding="utf-8").read()
        for target in re.findall(r"\]\(([^)#\s]+)\)", body):
            if target.startswith(("http://", "https://")):
                continue
            path = os.path.normpath(os.path.join(os.path.dirname(page), target))
            assert os.path.exists(path), (page, target)
