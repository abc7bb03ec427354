"""Score option sets on the tuning half, on the original meshes and their re-triangulations.

The quick loop behind the tessellation work: for the tuning models only (the
held-out half is never used to choose a parameter), segment the originals and
the ``remesh.py`` variants with the given options, and print 1-RI against
people on each and the self-consistency (1-RI between variant and original)
per variant. ``--auto`` uses the automatic count instead of the target k.

Usage::

    python benchmarks/tune_tessellation.py --variants VARIANTS --out /tmp/tt -o volume=area ...
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from split import split_ids  # noqa: E402
from tessellation import VARIANTS, consistency, summarize_values  # noqa: E402

from meshlab_spectral.cli import _option_arg  # noqa: E402
from meshlab_spectral.evaluation.benchmark import resolve_data, run_benchmark  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                  "psb", "psb-dev.tar.xz"))
    p.add_argument("--variants", required=True)
    p.add_argument("--preset", default="default")
    p.add_argument("--out", required=True)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--auto", action="store_true")
    p.add_argument("--holdout", action="store_true", help="the held-out half instead (report only)")
    p.add_argument("--only", default="original," + ",".join(VARIANTS))
    p.add_argument("-o", "--option", action="append", type=_option_arg, default=[])
    a = p.parse_args()
    orig_dir, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    tune, hold = split_ids(table)
    ids = hold if a.holdout else tune
    out = {"options": dict(a.option), "preset": a.preset, "auto": a.auto}
    runs = a.only.split(",")
    for var in runs:
        data = a.data if var == "original" else os.path.join(a.variants, var)
        summary, failures = run_benchmark(data, os.path.join(a.out, var), a.preset, auto=a.auto,
                                          jobs=a.jobs, options=dict(a.option), ids=ids,
                                          references=False)
        row = {"RI": round(summary["overall"]["RI_error"], 4), "failures": len(failures),
               "within_1.5x": round(summary["segments"]["within_1.5x"], 3)}
        if var != "original" and "original" in runs:
            cons = []
            for mid in ids:
                o = os.path.join(a.out, "original", f"{mid}.seg")
                v = os.path.join(a.out, var, f"{mid}.seg")
                if os.path.exists(o) and os.path.exists(v):
                    cons.append(consistency(os.path.join(orig_dir, "off", f"{mid}.off"), o,
                                            os.path.join(a.variants, var, "off", f"{mid}.off"), v))
            c = summarize_values(cons)
            row.update(cons_median=round(c["median"], 4), cons_p90=round(c["p90"], 4),
                       cons_share=round(c["share_above_0.10"], 3))
        worst = max(summary["categories"].items(), key=lambda kv: kv[1]["RI_error"])
        row["worst"] = [worst[0], round(worst[1]["RI_error"], 3)]
        out[var] = row
    print(json.dumps(out))


if __name__ == "__main__":
    main()
