"""Scaling benchmark: time and peak memory per stage against the number of faces.

Meshes: a PSB human refined with pymeshlab's midpoint subdivision (x4 faces per
level) and numpy tori of matching sizes. Each (mesh, run) executes in a fresh
process so its peak resident memory (VmHWM) is its own, with the C heap set up as
the console command sets it (freed blocks reused: isolation/heap.py).

Usage::

    python benchmarks/scaling.py --psb ../shared/psb/psb-dev.tar.xz --sizes 10000,50000,200000,1000000,2000000 \
        --runs 3 --out benchmarks/results/scaling

Writes scaling.json, scaling.md and scaling.png (log-log time and memory).
"""

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)


def make_psb_meshes(psb, model, sizes, folder):
    """Subdivide one PSB model until each requested size is reached; return {size: path}."""
    import pymeshlab

    if psb.endswith((".tar", ".tar.xz", ".txz")):
        with tarfile.open(psb) as tf:
            member = tf.getmember(f"off/{model}.off")
            tf.extract(member, folder, filter="data")
        src = os.path.join(folder, "off", f"{model}.off")
    else:
        src = os.path.join(psb, "off", f"{model}.off")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(src)
    out = {}
    for size in sorted(sizes):
        while ms.current_mesh().face_number() < 0.8 * size:
            ms.meshing_surface_subdivision_midpoint(iterations=1,
                                                    threshold=pymeshlab.PercentageValue(0))
        n = ms.current_mesh().face_number()
        path = os.path.join(folder, f"psb{model}_{n}.ply")
        ms.save_current_mesh(path, binary=True, save_vertex_normal=False, save_vertex_color=False)
        out[size] = (path, n)
    return out


def make_tori(sizes, folder):
    import pymeshlab

    from meshlab_spectral.testing.synthetic import torus

    out = {}
    for size in sizes:
        n_minor = int(np.sqrt(size / 2 / 3))
        n_major = int(size / 2 / n_minor)
        v, f, _ = torus(3.0, 1.0, n_major, n_minor)
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
        path = os.path.join(folder, f"torus_{f.shape[0]}.ply")
        ms.save_current_mesh(path, binary=True, save_vertex_normal=False, save_vertex_color=False)
        out[size] = (path, f.shape[0])
    return out


CHILD = r"""
import json, resource, sys, time
t_all = time.perf_counter(); c_all = time.process_time()
import numpy as np
sys.path.insert(0, sys.argv[4])
from meshlab_spectral.isolation.heap import keep_freed_memory
keep_freed_memory()  # as the console command and batch workers do in their own processes
from meshlab_spectral.meshlab.filter import apply, load_meshset, save_meshset
path, k, preset, threads = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[5])
t = time.perf_counter(); c = time.process_time()
ms = load_meshset(path)
load = (time.perf_counter() - t, time.process_time() - c)
t = time.perf_counter(); c = time.process_time()
res = apply(ms, n_segments=k, preset=preset, threads=threads)
total_apply = (time.perf_counter() - t, time.process_time() - c)
stages = dict(res.segmentation.timings)
cpu_stages = dict(res.segmentation.cpu_timings)
stages["write_back"] = max(total_apply[0] - sum(stages.values()), 0.0)
cpu_stages["write_back"] = max(total_apply[1] - sum(cpu_stages.values()), 0.0)
stages["load"] = load[0]
cpu_stages["load"] = load[1]
hwm = 0
for line in open("/proc/self/status"):
    if line.startswith("VmHWM:"):
        hwm = int(line.split()[1]) / 1024
print(json.dumps({"load": load[0], "stages": stages, "cpu_stages": cpu_stages,
                  "end_to_end": load[0] + total_apply[0],
                  "cpu": load[1] + total_apply[1], "peak_mb": hwm,
                  "n_faces": int(res.segmentation.labels.size),
                  "n_segments": res.segmentation.n_segments}))
"""


def run_one(path, k, preset, threads=1, code=ROOT):
    out = subprocess.run([sys.executable, "-c", CHILD, path, str(k), preset, code, str(threads)],
                         capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else f"exit {out.returncode}"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--psb", default=os.path.join(ROOT, "..", "shared", "psb", "psb-dev.tar.xz"),
                   help="the benchmark archive (default: ../shared/psb/psb-dev.tar.xz beside the checkout)")
    p.add_argument("--model", default="1")
    p.add_argument("--sizes", default="10000,50000,200000,1000000,2000000")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--segments", type=int, default=10)
    p.add_argument("--preset", default="default")
    p.add_argument("--threads", default="1",
                   help="comma-separated thread counts (the call's threads=); several are run "
                        "interleaved, mesh by mesh and run by run, so their times compare side by side")
    p.add_argument("--code", default=ROOT,
                   help="comma-separated checkouts of the package to time (default: this one), "
                        "e.g. a `git worktree` of an older commit: run interleaved like --threads")
    p.add_argument("--out", default=os.path.join(HERE, "results", "scaling"))
    a = p.parse_args()
    if not os.path.isfile(a.psb):
        sys.exit(f"--psb {a.psb}: no such file; pass the Princeton Segmentation Benchmark archive "
                 "(../shared/psb/psb-dev.tar.xz from the project root)")
    sizes = [int(s) for s in a.sizes.split(",")]
    configs = [(os.path.abspath(c), int(t)) for c in a.code.split(",") for t in a.threads.split(",")]
    os.makedirs(a.out, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # Subdivision multiplies faces by 4, so several requested sizes can map
        # to one mesh: keep each mesh once.
        psb = {v[1]: v for v in make_psb_meshes(a.psb, a.model, sizes, tmp).values()}
        meshes = [("psb", *v) for _, v in sorted(psb.items())]
        meshes += [("torus", *v) for v in make_tori(sizes, tmp).values()]
        for kind, path, n in meshes:
            by_config = {c: [] for c in configs}
            for _ in range(a.runs):
                for code, t in configs:
                    by_config[code, t].append(run_one(path, a.segments, a.preset, t, code))
            for (code, t), runs in by_config.items():
                rows.append(summarise(kind, n, t, runs))
                if len({c for c, _ in configs}) > 1:  # several checkouts: say whose row
                    rows[-1].update(code=code, mesh=f"{kind} ({os.path.basename(code)})")
                print(json.dumps(rows[-1]), flush=True)
    report(rows, a, sys.argv)


def summarise(kind, n, threads, runs):
    """One row of the table: medians over a (mesh, thread count)'s runs."""
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return {"mesh": kind, "n_faces": n, "threads": threads, "error": runs[0]["error"]}
    def med(key):
        return float(np.median([r[key] for r in ok]))

    stage_names = list(ok[0]["stages"])
    return {"mesh": kind, "n_faces": n, "threads": threads, "runs": len(ok),
            "end_to_end_s": med("end_to_end"), "cpu_s": med("cpu"), "peak_mb": med("peak_mb"),
            "stages_s": {s: float(np.median([r["stages"][s] for r in ok])) for s in stage_names},
            "cpu_stages_s": {s: float(np.median([r["cpu_stages"][s] for r in ok]))
                             for s in stage_names},
            "n_segments": ok[0]["n_segments"]}


def report(rows, a, argv):
    ok = [r for r in rows if "error" not in r]
    exps = {}
    for kind, threads in {(r["mesh"], r.get("threads", 1)) for r in ok}:
        pts = [(r["n_faces"], r["end_to_end_s"]) for r in ok if r["mesh"] == kind
               and r.get("threads", 1) == threads and r["n_faces"] >= 40000]
        if len(pts) >= 2:
            x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
            exps[kind if threads == 1 else f"{kind} threads={threads}"] = float(
                np.polyfit(x, y, 1)[0])
    command = "python benchmarks/scaling.py " + " ".join(argv[1:])
    with open(os.path.join(a.out, "scaling.json"), "w") as fh:
        json.dump({"command": command, "rows": rows, "exponent_from_50k": exps}, fh, indent=1)
    order = ["load", "curvature", "checks", "shape_index", "graph", "coarsen", "eigen", "cuts",
             "refine", "write_back"]
    stage_names = sorted({s for r in ok for s in r["stages_s"]},
                         key=lambda s: order.index(s) if s in order else 99)
    lines = [f"Command: `{command}` (median of {a.runs} runs, each in a fresh process; "
             f"{a.segments} segments, preset {a.preset}); stage cells are wall / CPU seconds\n",
             "| mesh | faces | threads | end-to-end s | CPU s | peak MiB | "
             + " | ".join(stage_names) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(stage_names)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['mesh']} | {r['n_faces']} | {r.get('threads', 1)} | "
                         f"failed: {r['error']} |")
            continue
        lines.append(f"| {r['mesh']} | {r['n_faces']} | {r.get('threads', 1)} | "
                     f"{r['end_to_end_s']:.2f} | {r['cpu_s']:.2f} | "
                     f"{r['peak_mb']:.0f} | " + " | ".join(
                         f"{r['stages_s'].get(s, 0):.2f} / {r['cpu_stages_s'].get(s, 0):.2f}"
                         for s in stage_names) + " |")
    lines.append("\nLog-log slope of end-to-end time against faces (from 50k faces up): "
                 + ", ".join(f"{k}: {v:.2f}" for k, v in sorted(exps.items())))
    with open(os.path.join(a.out, "scaling.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for kind, threads in sorted({(r["mesh"], r.get("threads", 1)) for r in ok}):
            rr = sorted([r for r in ok if r["mesh"] == kind and r.get("threads", 1) == threads],
                        key=lambda r: r["n_faces"])
            n = [r["n_faces"] for r in rr]
            label = kind if threads == 1 else f"{kind}, threads={threads}"
            axes[0].loglog(n, [r["end_to_end_s"] for r in rr], "o-", label=label)
            axes[1].loglog(n, [r["peak_mb"] for r in rr], "o-", label=label)
        axes[0].set_xlabel("faces"); axes[0].set_ylabel("end-to-end seconds"); axes[0].legend()
        axes[1].set_xlabel("faces"); axes[1].set_ylabel("peak resident MiB"); axes[1].legend()
        for ax in axes:
            ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "scaling.png"), dpi=100)
    except ImportError:
        pass


if __name__ == "__main__":
    main()
