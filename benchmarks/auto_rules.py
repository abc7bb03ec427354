"""Stopping rules of the automatic mode, compared on deep hierarchies of the tuning models.

One deep automatic run per model (no threshold, down to 40 parts) holds what
every threshold of a rule would give, because an automatic run is a part of
that hierarchy:

- ``first`` (the default preset's ``stop_rule="first"``): the deep run's
  splits up to, not including, the first cut whose score is above T, capped
  at the preset's ``max_segments`` parts. This is exactly the automatic
  result (``tests/test_segment.py::test_an_automatic_run_is_the_prefix...``).
- ``score`` (``stop_rule="skip"``, the paper preset's rule): every split
  whose score passes T and whose parent split was performed
  (``Hierarchy.splits_at_score``), uncapped.
- ``crease``: as ``score``, on the cut's mean similarity factor instead.

Each threshold is scored by the mean 1-RI against people and the share of
models whose count is within 1.5x of the benchmark's k. The statistic,
``score = ratio * sqrt(faces of the part)``, is dimensionless; see the
README for how it behaves under remeshing. Tuning half only: the held-out
models are never used to choose. The chosen threshold is then checked on the
real path (``meshlab-spectral benchmark --k auto``).

Usage::

    python benchmarks/auto_rules.py --out benchmarks/results/auto_rules [--jobs 2]
"""

import argparse
import csv
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from split import split_ids  # noqa: E402

from meshlab_spectral.evaluation.benchmark import read_references, resolve_data  # noqa: E402
from meshlab_spectral.evaluation.metrics import rand_index_error  # noqa: E402
from meshlab_spectral.meshlab import fileio  # noqa: E402
from meshlab_spectral.isolation.pool import run_tasks  # noqa: E402

RULES = {
    # name: (statistic of a split, thresholds)
    "first": ("score", np.round(np.arange(0.06, 0.30, 0.01), 3)),
    "score": ("score", np.round(np.arange(0.06, 0.30, 0.01), 3)),
    "crease": ("crease", np.round(np.arange(0.02, 0.40, 0.02), 3)),
}


def deep_model(mid, data_dir, options):
    """Deep automatic hierarchy of one model; per rule and threshold: count and 1-RI."""
    import meshlab_spectral as mls
    from meshlab_spectral.core.presets import PRESETS

    cap = int(options.get("max_segments", PRESETS["default"]["max_segments"]))

    seg = mls.segment_meshset(os.path.join(data_dir, "off", f"{mid}.off"), None,
                              **{**options, "max_score": np.inf, "explore": 1.0,
                                 "max_segments": 40})
    refs = read_references(data_dir, mid, seg.labels.size)
    h = seg.hierarchy
    out = {}
    for rule, (stat, thresholds) in RULES.items():
        rows = []
        for t in thresholds:
            if rule == "first":
                # The first split that is not natural (one hierarchy: forced cuts
                # come after every natural one).
                n = next((i for i, s in enumerate(h.splits)
                          if s.kind == "forced" or (s.kind == "cut" and s.score > t)),
                         len(h.splits))
                k = min(n + 1, cap)
                labels = seg.labels_at(k)
                rows.append((k, float(np.mean([rand_index_error(labels, r) for r in refs]))))
                continue
            kept, alive = [], {0}
            for i, s in enumerate(h.splits):
                value = getattr(s, stat)
                if s.node in alive and (s.kind == "component" or value <= t):
                    kept.append(i)
                    alive.update(s.children)
            labels = seg._finish(h._labels_of(kept))
            rows.append((len(kept) + 1, float(np.mean([rand_index_error(labels, r) for r in refs]))))
        out[rule] = rows
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                  "psb", "psb-dev.tar.xz"))
    p.add_argument("--out", required=True)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    data_dir, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    k_of = {r["id"]: int(r["k"]) for r in csv.DictReader(open(table), delimiter="\t")}
    tune, _ = split_ids(table)
    results = {r.key: r.value for r in run_tasks(deep_model, [(m, (m, data_dir, {}), {})
                                                              for m in tune], a.jobs) if r.ok}
    report = {"command": "python benchmarks/auto_rules.py " + " ".join(sys.argv[1:]), "rules": {}}
    lines = [f"Command: `{report['command']}`", "",
             f"Tuning models: {len(results)} of {len(tune)}.", "",
             "| rule | threshold | 1-RI | within 1.5x of k | median count / k |", "|---|---|---|---|---|"]
    for rule, (_, thresholds) in RULES.items():
        rows = []
        for j, t in enumerate(thresholds):
            counts = np.array([results[m][rule][j][0] for m in results])
            ri = np.array([results[m][rule][j][1] for m in results])
            ks = np.array([k_of[m] for m in results])
            ratio = counts / ks
            within = float(np.mean((ratio <= 1.5) & (ratio >= 1 / 1.5)))
            rows.append({"threshold": float(t), "RI": float(ri.mean()), "within_1.5x": within,
                         "median_ratio": float(np.median(ratio))})
            lines.append(f"| {rule} | {t:g} | {ri.mean():.4f} | {100 * within:.0f} % | "
                         f"{np.median(ratio):.2f} |")
        report["rules"][rule] = rows
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
