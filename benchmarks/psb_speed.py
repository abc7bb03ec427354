"""Per-mesh time on the PSB development half, one worker, several passes.

Usage: python benchmarks/psb_speed.py --runs 3 --presets default,paper --out benchmarks/results/psb_speed

Each pass is ``meshlab-spectral benchmark --jobs 1 --no-references``; a mesh's
time is the median over passes, then the median / 90th percentile / max over
meshes are reported.
"""

import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from meshlab_spectral.evaluation.benchmark import run_benchmark  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "psb", "psb-dev.tar.xz"))
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--presets", default="default,paper")
    p.add_argument("--out", default=os.path.join(HERE, "results", "psb_speed"))
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    lines = [f"Command: `python benchmarks/psb_speed.py {' '.join(sys.argv[1:])}`", "",
             "Per-mesh time on the 190 development models, one worker, target k: load + checks + "
             "pymeshlab curvature + segmentation, excluding Python start-up; a mesh's time is the "
             f"median of {a.runs} passes.", "",
             "| preset | meshes | median s | 90th pct s | max s | median peak MiB | max peak MiB | 1-RI |",
             "|---|---|---|---|---|---|---|---|"]
    out = {}
    for preset in a.presets.split(","):
        per = {}
        mem = {}
        ri = None
        for r in range(a.runs):
            summary, _ = run_benchmark(a.data, os.path.join(a.out, "runs", preset), preset, jobs=1,
                                       references=False)
            for mid, m in summary["models"].items():
                per.setdefault(mid, []).append(m["seconds"])
                mem.setdefault(mid, []).append(m["peak_mb"])
            ri = summary["overall"]["RI_error"]
        secs = np.array([np.median(v) for v in per.values()])
        peaks = np.array([np.median(v) for v in mem.values()])
        out[preset] = {"median_s": float(np.median(secs)), "p90_s": float(np.quantile(secs, 0.9)),
                       "max_s": float(secs.max()), "runs": a.runs}
        lines.append(f"| {preset} | {secs.size} | {np.median(secs):.3f} | {np.quantile(secs, 0.9):.3f} | "
                     f"{secs.max():.3f} | {np.median(peaks):.0f} | {peaks.max():.0f} | {ri:.3f} |")
        print(lines[-1], flush=True)
    with open(os.path.join(a.out, "psb_speed.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(os.path.join(a.out, "psb_speed.json"), "w") as fh:
        json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
