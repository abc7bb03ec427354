"""Choose the automatic-stopping threshold (max_score) on the tuning models.

For every tuning model, the preset's recursion is run to 2k segments and the
score of each split is recorded; the automatic rule then stops at the first
split whose score exceeds the threshold. This prints, for each candidate
threshold, the fraction of models whose chosen count is within a factor 1.5
of the benchmark's k, and the median ratio chosen / k.

Usage: python benchmarks/calibrate_auto.py --preset default
"""

import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from split import split_ids  # noqa: E402

from meshlab_spectral.evaluation.benchmark import read_table, resolve_data  # noqa: E402
from meshlab_spectral.runs.pool import run_tasks  # noqa: E402


def scores(path, k, preset):
    from meshlab_spectral.meshlab.filter import segment_meshset

    seg = segment_meshset(path, min(2 * k, 40), preset)
    return [s.score for s in seg.hierarchy.splits]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "psb", "psb-dev.tar.xz"))
    p.add_argument("--preset", default="default")
    p.add_argument("--holdout", action="store_true")
    a = p.parse_args()
    data_dir, table = resolve_data(a.data, "/tmp/mls-data")
    rows = {r[0]: r for r in read_table(table)}
    tune, hold = split_ids()
    ids = hold if a.holdout else tune
    tasks = [(i, (os.path.join(data_dir, "off", f"{i}.off"), rows[i][2], a.preset), {}) for i in ids]
    res = {r.key: r.value for r in run_tasks(scores, tasks, 2) if r.ok}
    out = []
    for tau in np.round(np.arange(0.02, 0.40, 0.01), 3):
        ratios = []
        for i, sc in res.items():
            n = 1
            for s in sc:
                if s > tau:
                    break
                n += 1
            ratios.append(n / rows[i][2])
        ratios = np.array(ratios)
        out.append((float(tau), float(np.mean((ratios <= 1.5) & (ratios >= 1 / 1.5))), float(np.median(ratios))))
        print(f"max_score={tau:.2f}: within 1.5x {out[-1][1]:.2f}, median chosen/k {out[-1][2]:.2f}")
    json.dump({"preset": a.preset, "scores": res}, open("/tmp/calibrate_auto.json", "w"))


if __name__ == "__main__":
    main()
