"""Single-mesh speed against CGAL's SDF segmentation, one process per mesh, as a user runs them.

For one mesh per category of the benchmark (the first model of each), both
programs run in a fresh process per mesh with the benchmark's target k, and
their wall times are measured in the same run (median of ``--runs``):

- ``meshlab-spectral segment IN OUT.ply -k K`` (everything: Python start-up,
  imports, loading, curvature, segmentation, writing the PLY);
- CGAL's ``sdf_values`` + ``segmentation_from_sdf_values`` (Debian's
  header-only libcgal-dev 5.5), through the small harness in
  ``benchmarks/cgal_sdf/sdf_segment.cpp``, built here with
  ``-DCGAL_DO_NOT_USE_BOYKOV_KOLMOGOROV_MAXFLOW_SOFTWARE`` (the bundled
  max-flow of CGAL 5.5.1 never resets its flow between alpha-expansion moves).

Also in the same run, for throughput (many meshes, as scripts and batch runs
see them):

- ``meshlab-spectral batch IN OUT --jobs 1`` over the same meshes copied to
  one folder (one worker process for all of them; the automatic count, as
  batch runs without ``-k``), against the sum of CGAL's per-mesh processes;
- the in-process call, one Python process for all meshes after one warm-up
  call: ``load_meshset`` + ``apply(ms, n_segments=k)`` + ``save_meshset`` per
  mesh, against CGAL's process for that mesh.

``--busy N`` repeats the measurement while N other processes spin on the
CPU (a machine with other work running). Also measured: the per-call
overhead (``meshlab-spectral --version`` and a 100-face mesh).

Usage::

    python benchmarks/cgal_speed.py --data ../shared/psb/psb-dev.tar.xz --out benchmarks/results/cgal_speed [--runs 3] [--busy 2]
"""

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from meshlab_spectral.evaluation.benchmark import resolve_data  # noqa: E402
from meshlab_spectral.meshlab import fileio  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "cgal_sdf", "sdf_segment.cpp")


def build(out_dir):
    exe = os.path.join(out_dir, "sdf_segment")
    if os.path.exists(exe) and os.path.getmtime(exe) > os.path.getmtime(SOURCE):
        return exe
    cmd = ["g++", "-O2", "-std=c++17", "-DNDEBUG", "-DCGAL_DO_NOT_USE_BOYKOV_KOLMOGOROV_MAXFLOW_SOFTWARE",
           SOURCE, "-o", exe, "-lgmp", "-lmpfr"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        sys.exit("cannot build the CGAL harness (apt-get install libcgal-dev g++):\n" + r.stderr[-2000:])
    return exe


def wall(cmd, env=None):
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr[-500:]}")
    return time.perf_counter() - t


IN_PROCESS = """
import json, sys, time
import numpy as np
import meshlab_spectral as mls
jobs, out, runs = json.loads(sys.argv[1]), sys.argv[2], int(sys.argv[3])
def once(path, k):
    t = time.perf_counter()
    ms = mls.load_meshset(path)
    mls.apply(ms, n_segments=k)
    mls.save_meshset(ms, out)
    return time.perf_counter() - t
once(*jobs[0])  # warm-up: imports and pymeshlab's plugins, paid once per process
print(json.dumps([float(np.median([once(path, k) for _ in range(runs)])) for path, k in jobs]))
"""


def in_process(jobs, runs, tmp):
    """Seconds per (path, k) of the in-process call, all in one fresh Python process."""
    r = subprocess.run([sys.executable, "-c", IN_PROCESS, json.dumps(jobs),
                        os.path.join(tmp, "inproc.ply"), str(runs)], capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"in-process timing failed: {r.stderr[-800:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def batch_wall(paths, cli, runs, tmp):
    """Wall seconds of one ``batch --jobs 1`` over copies of ``paths`` (median of ``runs``)."""
    src = os.path.join(tmp, "batch_in")
    os.makedirs(src, exist_ok=True)
    for path in paths:
        shutil.copy(path, src)
    times = []
    for _ in range(runs):
        # A fresh output folder every time: into a used one, batch skips what is done.
        times.append(wall([cli, "batch", src, tempfile.mkdtemp(prefix="batch_out", dir=tmp),
                           "--jobs", "1", "-q"]))
    return float(np.median(times))


def spinners(n):
    code = "while True: pass"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def measure(rows, data_dir, exe, cli, runs, tmp):
    paths = [os.path.join(data_dir, "off", f"{mid}.off") for mid, _, _ in rows]
    inproc = in_process([[path, k] for path, (_, _, k) in zip(paths, rows)], runs, tmp)
    batch = batch_wall(paths, cli, runs, tmp)
    print(f"batch --jobs 1 over {len(paths)} meshes: {batch:.2f} s", flush=True)
    out = []
    for mid, cat, k in rows:
        path = os.path.join(data_dir, "off", f"{mid}.off")
        ours = [wall([cli, "segment", path, os.path.join(tmp, "o.ply"), "-k", str(k), "-q",
                      "--overwrite"]) for _ in range(runs)]
        cgal = [wall([exe, path, str(k), os.path.join(tmp, "o.seg")]) for _ in range(runs)]
        with open(path) as fh:
            faces = int(fh.read(256).split()[2])  # OFF header: OFF, vertices, faces
        out.append({"id": mid, "category": cat, "k": k, "faces": faces,
                    "ours_s": float(np.median(ours)), "cgal_s": float(np.median(cgal)),
                    "in_process_s": inproc[len(out)]})
        out[-1]["speedup"] = out[-1]["cgal_s"] / out[-1]["ours_s"]
        out[-1]["in_process_speedup"] = out[-1]["cgal_s"] / out[-1]["in_process_s"]
        print(f"{cat:10s} {mid:>4s} {faces:6d} faces  ours {out[-1]['ours_s']:6.2f} s  "
              f"in-process {out[-1]['in_process_s']:5.2f} s  CGAL {out[-1]['cgal_s']:6.2f} s  "
              f"x{out[-1]['speedup']:.1f}", flush=True)
    return out, batch


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--busy", type=int, default=0, help="also measure with N spinning processes")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    data_dir, table = resolve_data(a.data, os.path.join(a.out, ".data"))
    first = {}
    for r in csv.DictReader(open(table), delimiter="\t"):
        if r["category"] not in first:
            first[r["category"]] = (r["id"], r["category"], int(r["k"]))
    rows = list(first.values())
    build_dir = os.path.join(a.out, ".build")
    os.makedirs(build_dir, exist_ok=True)
    exe = build(build_dir)
    cli = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"
    report = {"command": "python benchmarks/cgal_speed.py " + " ".join(sys.argv[1:]),
              "cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        # Per-call overhead.
        from meshlab_spectral.testing import synthetic
        import pymeshlab

        v, f = synthetic.uv_sphere(1.0, 5, 10)  # 100 faces
        small = os.path.join(tmp, "small.ply")
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
        ms.save_current_mesh(small)
        report["version_s"] = float(np.median([wall([cli, "--version"]) for _ in range(5)]))
        report["small_mesh_s"] = float(np.median([wall([cli, "segment", small,
                                                         os.path.join(tmp, "s.ply"), "-k", "3",
                                                         "-q", "--overwrite"]) for _ in range(5)]))
        print(f"--version {report['version_s']:.2f} s, 100-face mesh {report['small_mesh_s']:.2f} s")
        report["quiet"], report["quiet_batch_s"] = measure(rows, data_dir, exe, cli, a.runs, tmp)
        if a.busy:
            procs = spinners(a.busy)
            try:
                report["busy"], report["busy_batch_s"] = measure(rows, data_dir, exe, cli, a.runs,
                                                                 tmp)
            finally:
                for pr in procs:
                    pr.kill()
    lines = [f"Command: `{report['command']}`", "",
             f"Per call: `meshlab-spectral --version` {report['version_s']:.2f} s; a 100-face "
             f"mesh, end to end, {report['small_mesh_s']:.2f} s (median of 5).", ""]
    for mode in ("quiet", "busy"):
        if mode not in report:
            continue
        rs = report[mode]
        sp = np.array([r["speedup"] for r in rs])
        inp = np.array([r["in_process_speedup"] for r in rs])
        total_cgal = float(sum(r["cgal_s"] for r in rs))
        report[f"{mode}_summary"] = {"median_speedup": float(np.median(sp)),
                                     "min_speedup": float(sp.min()),
                                     "median_in_process_speedup": float(np.median(inp)),
                                     "total_ours_s": float(sum(r["ours_s"] for r in rs)),
                                     "total_cgal_s": total_cgal,
                                     "batch_s": report[f"{mode}_batch_s"],
                                     "batch_speedup": total_cgal / report[f"{mode}_batch_s"]}
        title = "quiet machine" if mode == "quiet" else f"{a.busy} other processes spinning"
        lines += [f"### {title}", "",
                  "| category | id | faces | k | ours s (CLI) | ours s (in-process) | CGAL SDF s | "
                  "speed-up (CLI) | speed-up (in-process) |", "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['category']} | {r['id']} | {r['faces']} | {r['k']} | {r['ours_s']:.2f} | "
                  f"{r['in_process_s']:.2f} | {r['cgal_s']:.2f} | {r['speedup']:.1f}x | "
                  f"{r['in_process_speedup']:.1f}x |" for r in rs]
        s = report[f"{mode}_summary"]
        lines += ["", f"One CLI process per mesh: median speed-up {s['median_speedup']:.1f}x (lowest "
                      f"{s['min_speedup']:.1f}x); all {len(rs)} meshes: {s['total_ours_s']:.1f} s "
                      f"against {s['total_cgal_s']:.1f} s ({s['total_cgal_s'] / s['total_ours_s']:.1f}x).",
                  "",
                  f"`batch --jobs 1` over the {len(rs)} meshes (automatic count): {s['batch_s']:.2f} s "
                  f"against CGAL's {s['total_cgal_s']:.1f} s ({s['batch_speedup']:.1f}x). In-process "
                  f"call: median speed-up {s['median_in_process_speedup']:.1f}x.", ""]
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
