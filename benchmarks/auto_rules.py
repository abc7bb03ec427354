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
- ``first_crease``: ``first`` at the preset's own ``max_score``, also stopping at
  the first cut whose crease strength (the mean similarity factor along it: 1
  through smooth surface, near 0 along a concave crease or a saddle) is above
  T: a natural cut must follow a crease.

Each threshold is scored by the mean 1-RI against people and the share of
models whose count is within 1.5x of the benchmark's k. The statistic,
``score = ratio * sqrt(faces of the part)``, is dimensionless; see the
README for how it behaves under remeshing. Tuning half only: the held-out
models are never used to choose. The chosen threshold is then checked on the
real path (``meshlab-spectral benchmark --k auto``).

With ``--variants`` (the re-triangulated copies of ``../shared/psb/remesh.py``)
every copy is scored too, and 1-RI is the mean over the original and its copies
(the tuning objective); with ``--models all`` every model is run and the report
also gives the held-out half at the threshold chosen on the tuning half, and
leave-one-category-out: for each category, the threshold best on the other
eighteen, scored on it.

Usage::

    python benchmarks/auto_rules.py --out benchmarks/results/auto_rules [--jobs 2]
    python benchmarks/auto_rules.py --preset surface --variants ../remesh --models all \
        --out benchmarks/results/auto_rules_surface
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
    "first_crease": ("crease", np.round(np.append(np.arange(0.4, 0.81, 0.05), 1.0), 3)),
}
VARIANTS = ("iso", "dec", "half", "local")


def deep_model(mid, data_dir, options, preset="default"):
    """Deep automatic hierarchy of one model (``data_dir``: a folder with off/ and
    seg/Benchmark/); per rule and threshold: count and 1-RI."""
    import meshlab_spectral as mls
    from meshlab_spectral.core.presets import resolve_options

    params = resolve_options(preset, options)
    cap, max_score = int(params["max_segments"]), float(params["max_score"])

    seg = mls.segment_meshset(os.path.join(data_dir, "off", f"{mid}.off"), None, preset,
                              **{**options, "max_score": np.inf, "explore": 1.0,
                                 "max_segments": 40})
    refs = read_references(data_dir, mid, seg.labels.size)
    h = seg.hierarchy
    scored = {}  # thresholds that give the same parts are scored once

    def score(key, labels_of):
        if key not in scored:
            labels = labels_of()
            scored[key] = float(np.mean([rand_index_error(labels, r) for r in refs]))
        return scored[key]

    out = {}
    for rule, (stat, thresholds) in RULES.items():
        rows = []
        for t in thresholds:
            if rule in ("first", "first_crease"):
                # The first split that is not natural (one hierarchy: forced cuts
                # come after every natural one).
                def stops(s):
                    if s.kind == "forced":
                        return True
                    if s.kind != "cut":
                        return False
                    if rule == "first":
                        return s.score > t
                    return s.score > max_score or s.crease > t
                n = next((i for i, s in enumerate(h.splits) if stops(s)), len(h.splits))
                k = min(n + 1, cap, seg.n_levels)
                rows.append((k, score(("level", k), lambda: seg.labels_at(k))))
                continue
            kept, alive = [], {0}
            for i, s in enumerate(h.splits):
                value = getattr(s, stat)
                if s.node in alive and (s.kind == "component" or value <= t):
                    kept.append(i)
                    alive.update(s.children)
            rows.append((len(kept) + 1, score(("kept",) + tuple(kept),
                                              lambda: seg._finish(h._labels_of(kept)))))
        out[rule] = rows
    return out


def _summary(results, models, k_of, rule, j):
    """Mean 1-RI (over the models and their meshings), share within 1.5x, median ratio."""
    chosen = set(models)
    runs = [(m, value[rule][j]) for (m, _), value in results.items() if m in chosen]
    ratio = np.array([count / k_of[m] for m, (count, _) in runs])
    rows = [row for _, row in runs]
    return (float(np.mean([r for _, r in rows])),
            float(np.mean((ratio <= 1.5) & (ratio >= 1 / 1.5))), float(np.median(ratio)))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                  "psb", "psb-dev.tar.xz"))
    p.add_argument("--out", required=True)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--preset", default="default")
    p.add_argument("--variants", help="folder of the re-triangulated copies (iso/, dec/, half/, local/)")
    p.add_argument("--models", choices=("tune", "all"), default="tune",
                   help="the tuning half only (thresholds are chosen there), or every model")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    data_dir, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    rows_ = list(csv.DictReader(open(table), delimiter="\t"))
    k_of = {r["id"]: int(r["k"]) for r in rows_}
    cat_of = {r["id"]: r["category"] for r in rows_}
    tune, hold = split_ids(table)
    models = tune + (hold if a.models == "all" else [])
    meshings = ("original",) + (VARIANTS if a.variants else ())
    folder = {"original": data_dir, **{v: os.path.join(a.variants, v) for v in VARIANTS
                                       if a.variants}}
    tasks = [((m, mesh), (m, folder[mesh], {}, a.preset), {}) for m in models for mesh in meshings]
    results = {r.key: r.value for r in run_tasks(deep_model, tasks, a.jobs) if r.ok}
    report = {"command": "python benchmarks/auto_rules.py " + " ".join(sys.argv[1:]),
              "preset": a.preset, "meshings": list(meshings), "rules": {}}
    done = sorted({m for m, _ in results} & set(tune), key=int)
    lines = [f"Command: `{report['command']}`", "",
             f"Preset {a.preset}; meshings: {', '.join(meshings)} (1-RI: the mean over them).", "",
             f"Tuning models: {len(done)} of {len(tune)}.", "",
             "| rule | threshold | 1-RI | within 1.5x of k | median count / k |", "|---|---|---|---|---|"]
    for rule, (_, thresholds) in RULES.items():
        rows = []
        for j, t in enumerate(thresholds):
            ri, within, median = _summary(results, done, k_of, rule, j)
            rows.append({"threshold": float(t), "RI": ri, "within_1.5x": within,
                         "median_ratio": median})
            lines.append(f"| {rule} | {t:g} | {ri:.4f} | {100 * within:.0f} % | {median:.2f} |")
        report["rules"][rule] = rows
    if a.models == "all":
        lines += ["", "Held-out half at the tuning half's best threshold, and leave one category "
                  "out (each category scored at the threshold best on the other eighteen):", "",
                  "| rule | tuning: threshold | 1-RI | held-out: 1-RI | within 1.5x | "
                  "leave one category out: 1-RI | within 1.5x |", "|---|---|---|---|---|---|---|"]
        held = sorted({m for m, _ in results} & set(hold), key=int)
        every = sorted({m for m, _ in results}, key=int)
        report["cross_validation"] = {}
        for rule, (_, thresholds) in RULES.items():
            j = min(range(len(thresholds)), key=lambda i: report["rules"][rule][i]["RI"])
            ri_h, within_h, _ = _summary(results, held, k_of, rule, j)
            scored = []
            for c in sorted(set(cat_of[m] for m in every)):
                rest = [m for m in every if cat_of[m] != c]
                inside = {m for m in every if cat_of[m] == c}
                best = min(range(len(thresholds)),
                           key=lambda i: _summary(results, rest, k_of, rule, i)[0])
                scored += [(value[rule][best], k_of[m]) for (m, _), value in results.items()
                           if m in inside]
            loco = float(np.mean([r for (_, r), _ in scored]))
            loco_within = float(np.mean([2 / 3 <= c / k <= 1.5 for (c, _), k in scored]))
            report["cross_validation"][rule] = {
                "threshold": float(thresholds[j]), "tuning_RI": report["rules"][rule][j]["RI"],
                "held_out_RI": ri_h, "held_out_within_1.5x": within_h, "loco_RI": loco,
                "loco_within_1.5x": loco_within}
            lines.append(f"| {rule} | {thresholds[j]:g} | {report['rules'][rule][j]['RI']:.4f} | "
                         f"{ri_h:.4f} | {100 * within_h:.0f} % | {loco:.4f} | "
                         f"{100 * loco_within:.0f} % |")
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
