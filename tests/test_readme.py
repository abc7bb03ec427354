"""The README's Python example runs as written."""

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
