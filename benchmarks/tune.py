"""Score option sets on the tuning models (and, with --holdout, the held-out ones).

Usage::

    python benchmarks/tune.py --data ../shared/psb/psb-dev.tar.xz --preset paper \
        -o concavity=8 -o edge_length=true [--holdout] [--auto]

Prints overall and worst-category 1-RI; the full report goes to --out.
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from split import split_ids  # noqa: E402

from meshlab_spectral.evaluation.benchmark import resolve_data, run_benchmark  # noqa: E402
from meshlab_spectral.cli import _option_arg  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "psb", "psb-dev.tar.xz"))
    p.add_argument("--preset", default="paper")
    p.add_argument("--out", default="/tmp/tune")
    p.add_argument("--holdout", action="store_true")
    p.add_argument("--all", action="store_true")
    p.add_argument("--auto", action="store_true")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("-o", "--option", action="append", type=_option_arg, default=[])
    a = p.parse_args()
    # The split comes from the data's own table (unpacked once into OUT/.data,
    # where run_benchmark looks too).
    _, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    tune, hold = split_ids(table)
    ids = None if a.all else (hold if a.holdout else tune)
    summary, failures = run_benchmark(a.data, a.out, a.preset, auto=a.auto, jobs=a.jobs,
                                      options=dict(a.option), ids=ids, references=False)
    o = summary["overall"]
    worst = max(summary["categories"].items(), key=lambda kv: kv[1]["RI_error"])
    print(json.dumps({"options": dict(a.option), "preset": a.preset, "n": len(summary["models"]),
                      "RI": round(o["RI_error"], 4), "CD": round(o["CD"], 4), "HD": round(o["HD"], 4),
                      "GCE": round(o["GCE"], 4), "worst": [worst[0], round(worst[1]["RI_error"], 3)],
                      "seg_ratio": summary["segments"], "failures": len(failures)}))


if __name__ == "__main__":
    main()
