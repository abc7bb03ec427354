"""Tuning / held-out averages of a benchmark run (from its results.json).

Usage: python benchmarks/split_report.py benchmarks/results/default/results.json
"""

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from split import split_pairs  # noqa: E402

METRICS = ("RI_error", "HD", "Rm", "Rf", "CD", "GCE", "LCE", "NPRI", "GCE_faces", "LCE_faces")


def split_means(results):
    tune, hold = split_pairs((mid, r["category"]) for mid, r in results["models"].items())
    out = {}
    for name, ids in (("tuning", tune), ("held-out", hold)):
        rows = [results["models"][i] for i in ids if i in results["models"]]
        out[name] = {k: float(np.nanmean([r[k] for r in rows])) for k in METRICS}
        out[name]["n"] = len(rows)
    return out


if __name__ == "__main__":
    for path in sys.argv[1:]:
        res = json.load(open(path))
        for name, m in split_means(res).items():
            print(f"{res['method']:>20} {name:>9} (n={m['n']}): " + ", ".join(f"{k}={m[k]:.3f}" for k in METRICS))
