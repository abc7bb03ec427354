"""Ablation of the default preset: each ingredient switched off in turn, all metrics.

Usage::

    python benchmarks/ablation.py --data ../shared/psb/psb-dev.tar.xz --out benchmarks/results/ablation

Runs the benchmark (all 190 development models, target k) for the default
preset and for each variant below, and writes ablation.md / ablation.json.
"""

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from split import split_ids  # noqa: E402

from meshlab_spectral.evaluation.benchmark import resolve_data, run_benchmark  # noqa: E402
from meshlab_spectral.evaluation import METRICS  # noqa: E402
from meshlab_spectral.core.presets import PRESETS  # noqa: E402


def variants(base):
    """(name, what is switched off, option overrides) for the default preset ``base``."""
    out = [("default", "nothing", {})]
    if base["band_rule"] != "none":
        out.append(("- shape-index rule", "band_rule = none (no 0.1 weights)", {"band_rule": "none"}))
    if base["concavity"]:
        out.append(("- concavity", "concavity = 0", {"concavity": 0.0}))
    if base["edge_length"]:
        out.append(("- edge length", "edge_length = false", {"edge_length": False}))
    if base["split_order"] != "faces":
        out.append(("- split by Cheeger ratio", "split_order = faces (paper)", {"split_order": "faces"}))
    if base["balance"] != 1.0:
        out.append(("- balance", "balance = 1 (plain Cheeger ratio)", {"balance": 1.0}))
    if base["forced_balance"] is not None:
        out.append(("- forced cuts", "forced_balance = null (every cut at balance)",
                    {"forced_balance": None}))
    if base["refine_rounds"]:
        out.append(("- boundary refinement", "refine_rounds = 0", {"refine_rounds": 0}))
    if base["multi_sweep"]:
        out.append(("- multi-vector sweep", "multi_sweep = false, n_vectors = 2",
                    {"multi_sweep": False, "n_vectors": 2}))
    if base["coarsen"]:
        out.append(("- coarsening", "coarsen = 0 (direct solve)", {"coarsen": 0}))
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "psb", "psb-dev.tar.xz"))
    p.add_argument("--out", default=os.path.join(HERE, "results", "ablation"))
    p.add_argument("--preset", default="default")
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    base = PRESETS[a.preset]
    # Unpack an archive once for all the variants, not once per run directory.
    data_dir, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    tune, hold = split_ids(table)
    rows = []
    for name, what, opts in variants(base):
        summary, failures = run_benchmark(data_dir, os.path.join(a.out, "runs", name.strip("- ").replace(" ", "_")),
                                          a.preset, jobs=a.jobs, options=opts, references=False,
                                          table=table)
        ho = [summary["models"][i]["RI_error"] for i in hold if i in summary["models"]]
        rows.append({"variant": name, "switched_off": what, "options": opts, **summary["overall"],
                     "holdout_RI_error": sum(ho) / len(ho), "failures": len(failures),
                     "worst_category": max(summary["categories"].items(),
                                           key=lambda kv: kv[1]["RI_error"])[0]})
        print(json.dumps(rows[-1]), flush=True)
    cmd = "python benchmarks/ablation.py " + " ".join(sys.argv[1:])
    with open(os.path.join(a.out, "ablation.json"), "w") as fh:
        json.dump({"command": cmd, "rows": rows}, fh, indent=1)
    lines = [f"Command: `{cmd}` (190 development models, target k)\n",
             "| variant | switched off | " + " | ".join(METRICS) + " | held-out 1-RI |",
             "|---|---|" + "---|" * (len(METRICS) + 1)]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['switched_off']} | " + " | ".join(f"{r[k]:.3f}" for k in METRICS)
                     + f" | {r['holdout_RI_error']:.3f} |")
    with open(os.path.join(a.out, "ablation.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
