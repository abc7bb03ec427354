"""How much choosing among several runs could gain, per category (a diagnostic, not a method).

Given benchmark output directories of the same models made with different
options (``benchmarks/tune.py --out DIR ...`` or ``meshlab-spectral benchmark``),
prints per category the mean 1-RI of

- the first run,
- the *medoid* run of each model: the run with the least summed 1-RI to the
  other runs (needs no human segmentation, so it is a usable method),
- the *oracle*: each model's best run judged against the human segmentations
  (uses the answer, so it only bounds what any choice among these runs can do).

Usage::

    python benchmarks/run_choice.py DIR1 DIR2 [DIR3 ...]
"""

import argparse
import json
import os
from collections import defaultdict

import numpy as np

from meshlab_spectral.errors import MeshError
from meshlab_spectral.evaluation import rand_index_error
from meshlab_spectral.meshlab.fileio import read_seg


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="benchmark output directories (results.json + ID.seg)")
    a = p.parse_args()
    if len(a.runs) < 2:
        p.error("give at least two run directories")
    results = []
    for d in a.runs:
        path = os.path.join(d, "results.json")
        try:
            with open(path) as fh:
                results.append(json.load(fh)["models"])
        except (OSError, ValueError, KeyError) as exc:
            p.error(f"{path}: not a benchmark results file ({exc})")
    ids = sorted(set.intersection(*(set(r) for r in results)), key=int)
    if not ids:
        p.error("the runs have no model in common")
    rows = defaultdict(list)
    for mid in ids:
        scores = np.array([r[mid]["RI_error"] for r in results])
        n_faces = results[0][mid].get("n_faces")
        try:
            labels = [read_seg(os.path.join(d, f"{mid}.seg"), n_faces) for d in a.runs]
        except MeshError as exc:
            p.error(str(exc))
        apart = np.zeros((len(labels), len(labels)))
        for i in range(len(labels)):
            for j in range(i + 1, len(labels)):
                apart[i, j] = apart[j, i] = rand_index_error(labels[i], labels[j])
        medoid = int(np.argmin(apart.sum(axis=1)))  # ties: the earliest run
        rows[results[0][mid]["category"]].append((scores[0], scores[medoid], scores.min()))
    every = np.array([x for v in rows.values() for x in v])
    print(f"{len(ids)} models, {len(a.runs)} runs; mean 1-RI")
    print(f"{'category':<10} {'first':>7} {'medoid':>7} {'oracle':>7}")
    for cat in sorted(rows):
        m = np.mean(rows[cat], axis=0)
        print(f"{cat:<10} {m[0]:7.3f} {m[1]:7.3f} {m[2]:7.3f}")
    m = every.mean(axis=0)
    print(f"{'overall':<10} {m[0]:7.4f} {m[1]:7.4f} {m[2]:7.4f}")


if __name__ == "__main__":
    main()
