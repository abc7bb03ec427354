"""Pictures of segmented models: the first model(s) of each category.

Usage::

    python benchmarks/render_gallery.py --data DIR --segs benchmarks/results/default \
        --out benchmarks/results/gallery --per-category 3

``--segs`` is a benchmark output folder holding {id}.seg (``meshlab-spectral benchmark --out``).
"""

import argparse
import csv
import os
import sys


sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshlab_spectral.evaluation.benchmark import resolve_data  # noqa: E402
from meshlab_spectral.meshlab.fileio import read_seg  # noqa: E402
from meshlab_spectral.meshlab.filter import load_meshset, palette  # noqa: E402
from meshlab_spectral.views.render import render_views  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "psb", "psb-dev.tar.xz"))
    p.add_argument("--segs", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--per-category", type=int, default=3)
    p.add_argument("--label", default="default")
    a = p.parse_args()
    data_dir, table = resolve_data(a.data, os.path.join(a.segs, ".data"))
    rows = list(csv.DictReader(open(table), delimiter="\t"))
    seen = {}
    os.makedirs(a.out, exist_ok=True)
    for r in rows:
        if seen.get(r["category"], 0) >= a.per_category:
            continue
        seg_path = os.path.join(a.segs, f"{r['id']}.seg")
        if not os.path.exists(seg_path):
            continue
        seen[r["category"]] = seen.get(r["category"], 0) + 1
        ms = load_meshset(os.path.join(data_dir, "off", f"{r['id']}.off"))
        m = ms.current_mesh()
        labels = read_seg(seg_path, m.face_number())
        render_views(m.vertex_matrix(), m.face_matrix(), palette(labels.max() + 1)[labels],
                     os.path.join(a.out, f"{r['category'].lower()}_{r['id']}.png"), size=3.0,
                     title=f"{r['category']} {r['id']}: {labels.max() + 1} segments ({a.label}, k={r['k']})")
        print(r["category"], r["id"], flush=True)


if __name__ == "__main__":
    main()
