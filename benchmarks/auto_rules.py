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
- ``significance`` (option ``significance=(c, s)``, ``max_significance=T``): stop
  at the first split, forced ones included, whose ``score * crease**c *
  share**(-s)`` is above T (``share``: the smaller side's share of the area),
  capped at 12 parts. Exponents and threshold are chosen together on a grid, on
  the tuning half, by ``1-RI - 0.05 x (share of models within 1.5x of k)`` (a
  tenth more models within 1.5x is worth 0.005 of 1-RI); reported with the
  held-out half and leave-one-category-out (all three chosen on the other
  eighteen categories). With one hierarchy the deep run goes on through forced
  cuts (``max_significance=inf``) to 26 levels, so every threshold is a prefix.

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
#: The significance rule's grid: crease exponents, size exponents, thresholds.
SIGNIFICANCE_GRID = ((0.0, 1.0, 2.0, 3.0, 4.0), tuple(np.round(np.arange(0.0, 2.01, 0.2), 1)),
                     np.round(np.exp(np.linspace(np.log(0.01), np.log(10.0), 140)), 5))
#: Worth of the share of models within 1.5x of k, in 1-RI, in the significance choice.
WITHIN_WEIGHT = 0.05


def deep_model(mid, data_dir, options, preset="default"):
    """Deep automatic hierarchy of one model (``data_dir``: a folder with off/ and
    seg/Benchmark/); per rule and threshold: count and 1-RI."""
    import meshlab_spectral as mls
    from meshlab_spectral.core.presets import resolve_options

    params = resolve_options(preset, options)
    cap, max_score = int(params["max_segments"]), float(params["max_score"])

    deep = {"max_score": np.inf, "explore": 1.0, "max_segments": 40}
    if params["one_hierarchy"]:
        # Through forced cuts too (the significance rule may keep them), to 2 x 12 + 2 levels.
        deep = {"significance": params["significance"] or (0.0, 0.0),
                "max_significance": np.inf, "max_segments": cap}
    seg = mls.segment_meshset(os.path.join(data_dir, "off", f"{mid}.off"), None, preset,
                              **{**options, **deep})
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
    total = h.nodes[0].area
    out["splits"] = [(s.kind, s.score, s.crease, min(s.areas) / total) for s in h.splits]
    out["levels"] = [score(("level", k), lambda k=k: seg.labels_at(k))
                     for k in range(1, seg.n_levels + 1)]
    return out


def significance_levels(value, exponents, thresholds, cap=12):
    """The significance rule's automatic count on one deep run (``deep_model``'s value)
    for every threshold: the splits before the first one (components excepted) whose
    :func:`~meshlab_spectral.core.recursive.significance_of` is above it, capped."""
    from meshlab_spectral.core.recursive import significance_of

    values = np.array([-np.inf if kind == "component"
                       else significance_of(score, crease, share, exponents)
                       for kind, score, crease, share in value["splits"]] or [-np.inf])
    # The first split above T is the first prefix maximum above T.
    n = np.searchsorted(np.maximum.accumulate(values), thresholds, side="right")
    n = np.minimum(n, len(value["splits"]))
    return np.minimum(n + 1, min(cap, len(value["levels"])))


class SignificanceGrid:
    """Every run's count and 1-RI at every grid point (computed once), and the mean
    1-RI and share within 1.5x of k over any set of models."""

    def __init__(self, results, k_of):
        self.keys = [(c, s) for c in SIGNIFICANCE_GRID[0] for s in SIGNIFICANCE_GRID[1]]
        self.thresholds = SIGNIFICANCE_GRID[2]
        self.runs = list(results)
        self.ri = np.empty((len(self.runs), len(self.keys), len(self.thresholds)))
        self.within = np.empty_like(self.ri, dtype=bool)
        for i, (m, mesh) in enumerate(self.runs):
            value = results[(m, mesh)]
            levels = np.asarray(value["levels"])
            for j, key in enumerate(self.keys):
                k = significance_levels(value, key, self.thresholds)
                self.ri[i, j], self.within[i, j] = levels[k - 1], (k * 1.5 >= k_of[m]) & \
                    (k <= 1.5 * k_of[m])

    def rows(self, keep):
        return np.array([keep(m, mesh) for m, mesh in self.runs])

    def best(self, rows):
        """(exponents, threshold) minimising 1-RI - WITHIN_WEIGHT x within over ``rows``."""
        objective = self.ri[rows].mean(axis=0) - WITHIN_WEIGHT * self.within[rows].mean(axis=0)
        j, t = np.unravel_index(np.argmin(objective), objective.shape)
        return j, t

    def at(self, rows, j, t):
        return float(self.ri[rows, j, t].mean()), float(self.within[rows, j, t].mean())


def significance_report(results, tune, hold, k_of, cat_of, meshings):
    """The chosen exponents and threshold, held out and left one category out (lines)."""
    grid = SignificanceGrid(results, k_of)
    tune_, hold_ = set(tune), set(hold)
    j, t = grid.best(grid.rows(lambda m, mesh: m in tune_))
    (c, s), threshold = grid.keys[j], float(grid.thresholds[t])
    lines = ["", "Significance rule (exponents and threshold chosen together on the tuning half "
             f"by 1-RI - {WITHIN_WEIGHT:g} x within 1.5x): c = {c:g}, s = {s:g}, "
             f"T = {threshold:.3g}", "", "| models | mesh | 1-RI | within 1.5x |", "|---|---|---|---|"]
    rows = {}
    for name, ids in (("tuning", tune_), ("held-out", hold_), ("all", tune_ | hold_)):
        for mesh in meshings + ("mean",):
            keep = grid.rows(lambda m, x: m in ids and mesh in ("mean", x))
            if keep.any():
                rows[f"{name}/{mesh}"] = grid.at(keep, j, t)
                lines.append(f"| {name} | {mesh} | {rows[f'{name}/{mesh}'][0]:.4f} | "
                             f"{100 * rows[f'{name}/{mesh}'][1]:.0f} % |")
    ri, within = [], []
    for cat in sorted(set(cat_of[m] for m, _ in grid.runs)):
        jc, tc = grid.best(grid.rows(lambda m, _: cat_of[m] != cat))
        inside = grid.rows(lambda m, _: cat_of[m] == cat)
        ri += list(grid.ri[inside, jc, tc])
        within += list(grid.within[inside, jc, tc])
    loco = (float(np.mean(ri)), float(np.mean(within)))
    lines += ["", "Leave one category out (exponents and threshold chosen on the other eighteen): "
              f"1-RI {loco[0]:.4f}, within 1.5x {100 * loco[1]:.0f} %"]
    return lines, {"exponents": [c, s], "threshold": threshold, "rows": rows, "loco": loco}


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
    if a.models == "all":
        extra, report["significance"] = significance_report(results, tune, hold, k_of, cat_of,
                                                            meshings)
        lines += extra
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
