"""Where two triangulations of one surface get different parts: the first level at which
their hierarchies part, and how close the competing cuts were there.

For every model whose parts on a variant differ from the original's by more than
``--threshold`` (self-consistency, from a ``benchmarks/retriangulation.py`` results.json),
both meshes are segmented again with the same preset and options, and the levels
``2..k`` of the two hierarchies are compared (the variant's labels carried to the
original's faces by nearest face centre, 1-RI between them):

- **parting level** ``L``: the first level whose 1-RI exceeds ``--level-threshold``;
- **kind**: ``swap`` when the two agree again at level ``L + 1`` (the same two cuts, made
  in the other order: a near-tie in the ranking), else ``other cut`` (a leaf was cut
  elsewhere: a near-tie between cuts of one part, or a signal that moved);
- **gap**: in each hierarchy, the relative difference between the ratio of the split
  that made level ``L`` and of the next split, ``(r_next - r_L) / r_L`` (a small gap: the
  order of the two is a near-tie that any perturbation can flip).

Usage::

    python benchmarks/near_ties.py --psb PSB_DIR --variants VARIANTS \\
        --results benchmarks/results/retriangulation_surface/results.json \\
        --out benchmarks/results/near_ties_surface [--preset surface] [-o NAME=VALUE]
"""

import argparse
import json
import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from retriangulation import VARIANTS, _mesh  # noqa: E402

from meshlab_spectral.cli import _option_arg  # noqa: E402
from meshlab_spectral.evaluation.benchmark import read_table  # noqa: E402
from meshlab_spectral.evaluation.metrics import rand_index_error  # noqa: E402
from meshlab_spectral.isolation.pool import run_tasks  # noqa: E402


def _segment(path, k, preset, options):
    from meshlab_spectral.core.presets import resolve_options
    from meshlab_spectral.core.segmentation import segment

    v, f = _mesh(path)
    if resolve_options(preset, options)["curvature_scale"]:
        k1 = k2 = np.zeros(len(v))
    else:
        from meshlab_spectral.meshlab.curvature import principal_curvatures
        k1, k2 = principal_curvatures(v, f)
    seg = segment(v, f, k1, k2, k, preset, **options)
    levels = [seg.labels_at(j) for j in range(1, seg.n_levels + 1)]
    splits = [(s.ratio, s.kind) for s in seg.hierarchy.splits]
    return v, f, levels, splits


def parting(original, variant, mid, k, preset, options, level_threshold):
    """The comparison of one model's hierarchies (worker process)."""
    ov, of, o_levels, o_splits = _segment(original, k, preset, options)
    vv, vf, v_levels, v_splits = _segment(variant, k, preset, options)
    # Variant faces -> nearest original face: compare on the variant's faces (as the
    # self-consistency does).
    _, near = cKDTree(ov[of].mean(axis=1)).query(vv[vf].mean(axis=1))
    top = min(len(o_levels), len(v_levels), k + 1)
    errors = [float(rand_index_error(o_levels[j - 1][near], v_levels[j - 1]))
              for j in range(1, top + 1)]
    at = next((j for j in range(2, min(k, top) + 1) if errors[j - 1] > level_threshold), None)
    out = {"errors": errors, "level": at, "k": k}
    if at is None:
        return out

    def gap(splits):
        # splits[j - 2] made level j; the next split made level j + 1.
        if at - 1 >= len(splits):
            return None
        r, r_next = splits[at - 2][0], splits[at - 1][0]
        return float(abs(r_next - r) / r) if r > 0 else None

    out["kind"] = "swap" if at < top and errors[at] <= level_threshold else "other cut"
    out["gap_original"], out["gap_variant"] = gap(o_splits), gap(v_splits)
    # Whether the split that made the parting level was a natural cut or a forced one
    # (the count asked for more parts than the mesh has natural boundaries).
    out["split_kinds"] = [o_splits[at - 2][1], v_splits[at - 2][1]]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--psb", required=True)
    ap.add_argument("--tsv", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                 "psb", "nseg_dev.tsv"))
    ap.add_argument("--variants", required=True)
    ap.add_argument("--results", required=True, help="a retriangulation.py results.json")
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default=None, help="default: the results file's preset")
    ap.add_argument("--threshold", type=float, default=0.10)
    ap.add_argument("--level-threshold", type=float, default=0.05)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("-o", "--option", action="append", type=_option_arg, default=None)
    a = ap.parse_args()
    for path in (a.psb, a.variants, a.tsv, a.results):
        if not os.path.exists(path):
            sys.exit(f"{path}: not found")
    with open(a.results) as fh:
        prior = json.load(fh)
    preset = a.preset or prior["preset"]
    options = dict(a.option) if a.option is not None else prior.get("options", {})
    k_of = {mid: int(k) for mid, _, k in read_table(a.tsv)}
    tasks = []
    for mid, per in prior["models"].items():
        for name in VARIANTS:
            c = per.get(name + "_consistency")
            if c is not None and c > a.threshold:
                tasks.append(((mid, name), (os.path.join(a.psb, "off", f"{mid}.off"),
                                            os.path.join(a.variants, name, "off", f"{mid}.off"),
                                            mid, k_of[mid], preset, options,
                                            a.level_threshold), {}))
    t0 = time.perf_counter()
    rows = {}
    for r in run_tasks(parting, tasks, a.jobs):
        if r.ok:
            rows[r.key] = r.value
        else:
            print(f"{r.key}: {r.error}", file=sys.stderr)
    os.makedirs(a.out, exist_ok=True)
    found = [x for x in rows.values() if x["level"] is not None]
    kinds = {kind: [x for x in found if x["kind"] == kind] for kind in ("swap", "other cut")}
    gaps = [g for x in found for g in (x["gap_original"], x["gap_variant"]) if g is not None]
    lines = [f"Command: `python benchmarks/near_ties.py {' '.join(sys.argv[1:])}` "
             f"({(time.perf_counter() - t0) / 60:.0f} min on this machine)", "",
             f"Preset {preset}, options {json.dumps(options)}; model/variant pairs whose parts "
             f"differ by more than {a.threshold} (1-RI to the original's): {len(rows)}.", "",
             "| what | pairs | share |", "|---|---|---|"]
    n = max(len(rows), 1)
    lines.append(f"| hierarchies part before the target level (1-RI > {a.level_threshold}) "
                 f"| {len(found)} | {len(found) / n:.0%} |")
    lines.append(f"| - of which the same two cuts in the other order (swap) | "
                 f"{len(kinds['swap'])} | {len(kinds['swap']) / n:.0%} |")
    lines.append(f"| - of which another cut of a part (other cut) | "
                 f"{len(kinds['other cut'])} | {len(kinds['other cut']) / n:.0%} |")
    lines.append(f"| part only at the target level's last cut or later | "
                 f"{len(rows) - len(found)} | {(len(rows) - len(found)) / n:.0%} |")
    if gaps:
        g = np.abs(np.asarray(gaps))
        lines += ["", "Relative ratio gap |r_next - r| / r between the split that made the "
                  "parting level and the next split, over both hierarchies of every parting pair: "
                  f"median {np.median(g):.2f}, share below 0.10: {np.mean(g < 0.10):.0%}, "
                  f"below 0.25: {np.mean(g < 0.25):.0%}."]
        forced = [x for x in found if "forced" in x["split_kinds"]]
        lines.append(f"At the parting level, one of the two splits is a forced cut (no natural "
                     f"boundary left at that count) in {len(forced)} of {len(found)} pairs.")
        levels = np.asarray([x["level"] for x in found])
        ks = np.asarray([x["k"] for x in found])
        lines.append(f"Parting level: median {np.median(levels):.0f} "
                     f"(target k median {np.median(ks):.0f}); at level 2 (the first cut): "
                     f"{np.mean(levels == 2):.0%}.")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "near_ties.md"), "w") as fh:
        fh.write(text)
    with open(os.path.join(a.out, "near_ties.json"), "w") as fh:
        json.dump({"preset": preset, "options": options,
                   "pairs": {f"{m}/{v}": x for (m, v), x in rows.items()}}, fh, indent=1)
    print(text)


if __name__ == "__main__":
    main()
