"""The same surfaces, triangulated differently, must get the same parts: a quick, in-process check.

For the development originals and each variant made by ``../shared/psb/remesh.py``
(``iso``, ``dec``, ``half``, ``local``), segment every model with a preset (at the
benchmark's target count, or automatically) and report

- 1-RI against the people's segmentations carried to each mesh (mean over models),
- self-consistency: 1-RI between a variant's labels and the original's carried to
  the variant's faces by nearest face centre, as ``../shared/psb/consistency.py``
  computes it (median and share of models above 0.10),
- the mean 1-RI over the original and the four variants (the tuning objective),
- all of it for the tuning half, the held-out half and every model,
- the excess over people on the originals by face-area ratio (p90 / p10).

Only the Rand index is computed (``benchmarks/tessellation.py`` and the
``benchmark`` command compute every metric, 3-5x slower). The segmentation runs in
worker processes on the package's own API; pymeshlab's curvature is computed only
for presets that use it.

Usage::

    python ../shared/psb/remesh.py --psb PSB_DIR --tsv ../shared/psb/nseg_dev.tsv --out VARIANTS
    python benchmarks/retriangulation.py --psb PSB_DIR --variants VARIANTS \\
        --out benchmarks/results/retriangulation [--preset default] [--auto] [-o NAME=VALUE]

``PSB_DIR`` is the unpacked development half (``off/``, ``seg/Benchmark/``).
"""

import argparse
import glob
import json
import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from split import split_ids  # noqa: E402
from tessellation import area_ratio  # noqa: E402

from meshlab_spectral.cli import _option_arg  # noqa: E402
from meshlab_spectral.evaluation.benchmark import read_table  # noqa: E402
from meshlab_spectral.evaluation.metrics import rand_index_error  # noqa: E402
from meshlab_spectral.meshlab import fileio  # noqa: E402
from meshlab_spectral.meshlab.meshfile import scan_mesh_file  # noqa: E402
from meshlab_spectral.isolation.pool import run_tasks  # noqa: E402

VARIANTS = ("iso", "dec", "half", "local")


def _mesh(path):
    scan = scan_mesh_file(path)
    if scan is None or scan.problem:
        raise ValueError(f"{path}: {scan.problem if scan else 'unknown format'}")
    return scan.vertices, scan.triangles()[0]


def segment_model(folder, mid, k, preset, options, auto):
    """Labels of one model and its mean 1-RI against the people (worker process)."""
    from meshlab_spectral.core.presets import resolve_options
    from meshlab_spectral.core.segmentation import segment

    v, f = _mesh(os.path.join(folder, "off", f"{mid}.off"))
    params = resolve_options(preset, options)
    if params["curvature_scale"]:
        k1 = k2 = np.zeros(len(v))  # the preset measures curvature itself
    else:
        from meshlab_spectral.meshlab.curvature import principal_curvatures
        k1, k2 = principal_curvatures(v, f)
    diameters = None
    if params["thickness"]:
        from meshlab_spectral.meshlab.curvature import shape_diameter
        diameters = shape_diameter(v, f)
    t = time.perf_counter()
    seg = segment(v, f, k1, k2, None if auto else k, preset, diameters=diameters, **options)
    seconds = time.perf_counter() - t
    refs = sorted(glob.glob(os.path.join(folder, "seg", "Benchmark", mid, "*.seg")))
    ri = float(np.mean([rand_index_error(seg.labels, np.loadtxt(r, dtype=np.int64))
                        for r in refs]))
    return {"labels": seg.labels.tolist(), "RI_error": ri, "n_segments": seg.n_segments,
            "seconds": seconds}


def _summ(x):
    x = np.asarray([y for y in x if y is not None], float)
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "mean": float(x.mean()), "median": float(np.median(x)),
            "share_above_0.10": float(np.mean(x > 0.10))}


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--psb", required=True, help="unpacked development half (off/, seg/Benchmark/)")
    ap.add_argument("--tsv", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                 "psb", "nseg_dev.tsv"))
    ap.add_argument("--variants", required=True, help="remesh.py output root")
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--auto", action="store_true", help="automatic count instead of the target k")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--only-original", action="store_true", help="skip the variants")
    ap.add_argument("--variant-names", default=",".join(VARIANTS),
                    help="which variants (default: all four)")
    ap.add_argument("--people", help="a benchmark results.json (its Human row per model): "
                    "the excess over people by face-area ratio")
    ap.add_argument("--ids", default="", help="comma-separated model ids (default: every model)")
    ap.add_argument("-o", "--option", action="append", type=_option_arg, default=[])
    a = ap.parse_args()
    for path in (a.psb, a.variants, a.tsv):
        if not os.path.exists(path):
            raise SystemExit(f"no such file or folder: {path}")
    rows = read_table(a.tsv)
    if a.ids:
        keep = set(a.ids.split(","))
        rows = [r for r in rows if r[0] in keep]
    tune, hold = split_ids(a.tsv)
    options = dict(a.option)
    folders = {"original": a.psb, **{v: os.path.join(a.variants, v)
                                     for v in a.variant_names.split(",")
                                     if os.path.isdir(os.path.join(a.variants, v, "off"))
                                     and not a.only_original}}
    tasks = []
    for name, folder in folders.items():
        for mid, _, k in rows:
            if os.path.exists(os.path.join(folder, "off", f"{mid}.off")):
                tasks.append(((name, mid), (folder, mid, int(k), a.preset, options, a.auto), {}))
    t0 = time.perf_counter()
    res = {}
    for r in run_tasks(segment_model, tasks, a.jobs):
        if r.ok:
            res[r.key] = r.value
        else:
            print(f"{r.key}: {r.error}", file=sys.stderr)
    wall = time.perf_counter() - t0
    per = {}
    for (name, mid), val in res.items():
        per.setdefault(mid, {})[name] = val["RI_error"]
        per[mid][name + "_n"] = val["n_segments"]
    orig_mesh = {}
    for name in folders:
        if name == "original":
            continue
        for mid in per:
            if ("original", mid) not in res or (name, mid) not in res:
                continue
            if mid not in orig_mesh:
                orig_mesh[mid] = _mesh(os.path.join(a.psb, "off", f"{mid}.off"))
            ov, of = orig_mesh[mid]
            vv, vf = _mesh(os.path.join(folders[name], "off", f"{mid}.off"))
            _, near = cKDTree(ov[of].mean(axis=1)).query(vv[vf].mean(axis=1))
            lo = np.asarray(res["original", mid]["labels"])[near]
            per[mid][name + "_consistency"] = float(rand_index_error(lo, np.asarray(
                res[name, mid]["labels"])))
    k_of = {mid: int(k) for mid, _, k in rows}
    groups = {"tuning": tune, "held-out": hold, "all": [mid for mid, _, _ in rows]}
    report = {"command": "python benchmarks/retriangulation.py " + " ".join(sys.argv[1:]),
              "preset": a.preset, "options": options, "auto": a.auto, "wall_seconds": wall,
              "groups": {}, "models": per}
    for g, ids in groups.items():
        entry = {}
        for name in folders:
            entry[name] = {"RI_error": _summ(per.get(m, {}).get(name) for m in ids)}
            if name != "original":
                entry[name]["consistency"] = _summ(per.get(m, {}).get(name + "_consistency")
                                                   for m in ids)
        complete = [m for m in ids if all(name in per.get(m, {}) for name in folders)]
        entry["mean_over_meshings"] = float(np.mean([np.mean([per[m][n] for n in folders])
                                                     for m in complete])) if complete else None
        entry["n_complete"] = len(complete)
        ratio = [per[m]["original_n"] / k_of[m] for m in ids if "original_n" in per.get(m, {})]
        if ratio:
            ratio = np.asarray(ratio)
            entry["count_within_1.5x"] = float(np.mean((ratio >= 1 / 1.5) & (ratio <= 1.5)))
        report["groups"][g] = entry
    ratios = {mid: area_ratio(*orig_mesh[mid]) if mid in orig_mesh else
              area_ratio(*_mesh(os.path.join(a.psb, "off", f"{mid}.off"))) for mid in per}
    report["area_ratio"] = ratios
    os.makedirs(a.out, exist_ok=True)
    lines = [f"Command: `{report['command']}` ({wall / 60:.0f} min on this machine)", "",
             "| models | mesh | 1-RI vs people | self-consistency median | share > 0.10 |",
             "|---|---|---|---|---|"]
    for g, entry in report["groups"].items():
        if not entry["original"]["RI_error"].get("n"):
            continue
        for name in folders:
            e = entry[name]
            ri = e["RI_error"]
            c = e.get("consistency", {})
            lines.append(f"| {g} ({ri['n']}) | {name} | {ri.get('mean', float('nan')):.3f} | "
                         + (f"{c['median']:.3f} | {100 * c['share_above_0.10']:.0f} % |"
                            if c.get("n") else " | |"))
        if "count_within_1.5x" in entry:
            lines.append(f"| {g} | parts on the original within 1.5x of the benchmark's k | "
                         f"{100 * entry['count_within_1.5x']:.0f} % | | |")
        if entry["mean_over_meshings"] is not None and len(folders) > 1:
            lines.append(f"| {g} ({entry['n_complete']}) | mean over the original and variants | "
                         f"{entry['mean_over_meshings']:.3f} | | |")
    people = {}
    if a.people:
        with open(a.people) as fh:
            people = {m: v["RI_error"] for m, v in
                      json.load(fh)["references"]["Human"]["models"].items()}
    lines += ["", "On the originals, by how unevenly each is meshed (face-area ratio p90 / p10):", "",
              "| ratio | models | 1-RI | people (leave-one-out) | excess |", "|---|---|---|---|---|"]
    report["uneven"] = {}
    for lo, hi, label in ((0, 4, "< 4"), (4, 10, "4 to 10"), (10, np.inf, ">= 10"),
                          (4, np.inf, ">= 4 (uneven)")):
        ids = [m for m, r in ratios.items() if lo <= r < hi and "original" in per[m]]
        if not ids:
            continue
        ours = float(np.mean([per[m]["original"] for m in ids]))
        ppl = [people[m] for m in ids if m in people]
        row = {"n": len(ids), "RI_error": ours}
        cells = f"| {label} | {len(ids)} | {ours:.3f} | "
        if len(ppl) == len(ids):
            row["people"] = float(np.mean(ppl))
            cells += f"{row['people']:.3f} | {ours - row['people']:+.3f} |"
        else:
            cells += " | |"
        report["uneven"][label] = row
        lines.append(cells)
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
