"""Size and write time of the HTML view of big meshes (issue: a 1.1M-face page was 69 MB).

Tori of the given face counts (numpy, no data needed) are segmented into 10 parts, then
the page is written; the segmentation is timed apart from the page. The page's own share
is split into the levels (``labels_at`` of every level, a cost of the hierarchy that the
page asks for) and the rest (simplification, encoding, writing).

Usage::

    python benchmarks/html_size.py --faces 100000,1000000 --out benchmarks/results/html_size

Writes results.json and results.md.
"""

import argparse
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from meshlab_spectral.testing import synthetic  # noqa: E402
from meshlab_spectral.views import html  # noqa: E402


def measure(n_faces):
    import pymeshlab

    import meshlab_spectral as mls

    n_major = int(round((n_faces / 2) ** 0.5 * 2 ** 0.5))
    n_minor = max(8, n_faces // (2 * n_major))
    v, f = synthetic.torus(n_major=n_major, n_minor=n_minor)[:2]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    t = time.perf_counter()
    seg = mls.segment_meshset(ms, 10)
    t_seg = time.perf_counter() - t
    t = time.perf_counter()
    html._levels(seg)
    t_levels = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        page = os.path.join(tmp, "torus.html")
        t = time.perf_counter()
        html.write_html(v, f, seg, page, title="torus")
        t_page = time.perf_counter() - t
        size = os.path.getsize(page)
    return {"faces": int(f.shape[0]), "levels": seg.n_levels, "segment_s": round(t_seg, 2),
            "page_s": round(t_page, 2), "page_levels_s": round(t_levels, 2),
            "page_rest_s": round(t_page - t_levels, 2), "page_mb": round(size / 1e6, 2),
            "shown_faces": min(int(f.shape[0]), html.DISPLAY_FACES)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", default="100000,1000000")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "html_size"))
    args = ap.parse_args()
    rows = [measure(int(n)) for n in args.faces.split(",")]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "results.json"), "w") as fh:
        json.dump(rows, fh, indent=1)
    lines = ["| faces | shown | levels | page MB | page s (levels + rest) | segmentation s |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['faces']:,} | {r['shown_faces']:,} | {r['levels']} | {r['page_mb']} | "
              f"{r['page_s']} ({r['page_levels_s']} + {r['page_rest_s']}) | {r['segment_s']} |"
              for r in rows]
    with open(os.path.join(args.out, "results.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
