"""Tessellation benchmark: the same surfaces, triangulated differently, must get the same parts.

Inputs are the development models and their re-triangulated variants made by
``../shared/psb/remesh.py`` (iso: isotropic remeshing, dec: quadric decimation to
25 %, half: one half subdivided, local: the region near one extremity subdivided
twice), each in the benchmark's layout with the human
segmentations carried over. For every preset and variant this reports

- 1-RI against the carried-over human segmentations (the benchmark's protocol),
- self-consistency: 1 - Rand index between the segmentation of the variant and
  that of the original carried to the variant's faces by nearest face centroid
  (median, 90th percentile, share of models above 0.10), as ``consistency.py``
  in ``../shared/psb`` computes it,
- models refused (failures),

and, on the original meshes, the excess of 1-RI over people by how unevenly
each mesh is tessellated (90th / 10th percentile of face area: < 4, 4-10, >= 10).

Usage (make the variants first, once; about 20 minutes)::

    python ../shared/psb/remesh.py --psb PSB_DIR --tsv ../shared/psb/nseg_dev.tsv --out VARIANTS
    python benchmarks/tessellation.py --original ../shared/psb/psb-dev.tar.xz --variants VARIANTS \\
        --presets default,paper --out benchmarks/results/tessellation

``--reuse`` keeps segmentations already in ``OUT/runs/`` (re-scores them).
A variant folder that holds only some of the models is scored on those (the
count is in the table); a missing variant is skipped.
"""

import argparse
import json
import os
import sys

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from split import split_ids  # noqa: E402

from meshlab_spectral.evaluation.benchmark import read_table, resolve_data, run_benchmark  # noqa: E402
from meshlab_spectral.evaluation.metrics import rand_index_error  # noqa: E402
from meshlab_spectral.meshlab import fileio  # noqa: E402
from meshlab_spectral.meshlab.meshfile import scan_mesh_file  # noqa: E402

VARIANTS = ("iso", "dec", "half", "local")


def _mesh(path):
    scan = scan_mesh_file(path)
    return scan.vertices, scan.face_indices.reshape(-1, 3)


def _centroids(v, f):
    return v[f].mean(axis=1)


def area_ratio(v, f):
    """90th / 10th percentile of face area: how unevenly the mesh is tessellated."""
    a = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    lo = np.percentile(a, 10)
    return float(np.percentile(a, 90) / lo) if lo > 0 else float("inf")


def consistency(orig_off, orig_seg, var_off, var_seg):
    """1 - RI between the variant's labels and the original's carried to the variant's faces."""
    ov, of = _mesh(orig_off)
    vv, vf = _mesh(var_off)
    _, near = cKDTree(_centroids(ov, of)).query(_centroids(vv, vf))
    a = fileio.read_seg(orig_seg, len(of))[near]
    b = fileio.read_seg(var_seg, len(vf))
    return float(rand_index_error(a, b))


def _run(data, out, preset, reuse, references, jobs, ids=None):
    done = os.path.join(out, "results.json")
    if reuse and os.path.exists(done):
        with open(done) as fh:
            return json.load(fh)
    summary, failures = run_benchmark(data, out, preset, jobs=jobs, references=references,
                                      ids=ids)
    return {**summary, "failures": failures}


def summarize_values(x):
    x = np.asarray([v for v in x if v is not None], float)
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "share_above_0.10": float(np.mean(x > 0.10))}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--original", required=True, help="development models: folder or tar(.xz)")
    p.add_argument("--variants", required=True, help="remesh.py output root ({iso,dec,half}/...)")
    p.add_argument("--presets", default="default,paper")
    p.add_argument("--out", required=True)
    p.add_argument("--jobs", type=int, default=None)
    p.add_argument("--reuse", action="store_true", help="reuse runs already in OUT/runs")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    orig_dir, table = resolve_data(a.original, os.path.join(a.out, ".data"))
    rows = read_table(table)
    tune, hold = split_ids(table)
    report = {"command": "python benchmarks/tessellation.py " + " ".join(sys.argv[1:]),
              "presets": {}}
    ratios = {mid: area_ratio(*_mesh(os.path.join(orig_dir, "off", f"{mid}.off")))
              for mid, _, _ in rows}
    for preset in a.presets.split(","):
        runs = os.path.join(a.out, "runs", preset)
        res = {"original": _run(a.original, os.path.join(runs, "original"), preset, a.reuse,
                                True, a.jobs)}
        present = {}
        for var in VARIANTS:
            folder = os.path.join(a.variants, var, "off")
            if not os.path.isdir(folder):
                print(f"{var}: no such variant under {a.variants}, skipped", file=sys.stderr)
                continue
            have = {n[:-4] for n in os.listdir(folder) if n.endswith(".off")}
            present[var] = [mid for mid, _, _ in rows if mid in have]
            res[var] = _run(os.path.join(a.variants, var), os.path.join(runs, var), preset,
                            a.reuse, False, a.jobs, ids=present[var])
        entry = {"original": {"RI_error": res["original"]["overall"]["RI_error"],
                              "failures": len(res["original"]["failures"])}}
        for var in present:
            cons = {}
            for mid in present[var]:
                o_seg = os.path.join(runs, "original", f"{mid}.seg")
                v_seg = os.path.join(runs, var, f"{mid}.seg")
                if os.path.exists(o_seg) and os.path.exists(v_seg):
                    cons[mid] = consistency(os.path.join(orig_dir, "off", f"{mid}.off"), o_seg,
                                            os.path.join(a.variants, var, "off", f"{mid}.off"),
                                            v_seg)
                else:
                    cons[mid] = None
            entry[var] = {"RI_error": res[var]["overall"]["RI_error"], "n": len(present[var]),
                          "failures": len(res[var]["failures"]),
                          "consistency": summarize_values(cons.values()),
                          "consistency_tuning": summarize_values(cons[m] for m in tune if m in cons),
                          "consistency_holdout": summarize_values(cons[m] for m in hold if m in cons),
                          "models": cons}
        # Excess over people on the original meshes, by tessellation unevenness.
        models = res["original"]["models"]
        human = res["original"]["references"]["Human"]["models"]
        bins = {"< 4": [], "4 to 10": [], ">= 10": []}
        for mid, r in ratios.items():
            if mid in models and mid in human:
                key = "< 4" if r < 4 else ("4 to 10" if r < 10 else ">= 10")
                bins[key].append(models[mid]["RI_error"] - human[mid]["RI_error"])
        entry["uneven"] = {k: {"n": len(v), "excess_over_people": float(np.mean(v)) if v else None}
                           for k, v in bins.items()}
        report["presets"][preset] = entry
    report["area_ratio"] = ratios
    fileio.write_text(os.path.join(a.out, "results.json"), json.dumps(report, indent=1))
    lines = [f"Command: `{report['command']}`", "",
             "| preset | variant | models | 1-RI vs people | consistency median | p90 | share > 0.10 | refused |",
             "|---|---|---|---|---|---|---|---|"]
    for preset, e in report["presets"].items():
        lines.append(f"| {preset} | original | {len(rows)} | {e['original']['RI_error']:.3f} | | | | "
                     f"{e['original']['failures']} |")
        for var in VARIANTS:
            if var not in e:
                continue
            c = e[var]["consistency"]
            lines.append(f"| {preset} | {var} | {e[var]['n']} | {e[var]['RI_error']:.3f} | {c.get('median', float('nan')):.3f} | "
                         f"{c.get('p90', float('nan')):.3f} | {100 * c.get('share_above_0.10', float('nan')):.0f} % | "
                         f"{e[var]['failures']} |")
    lines += ["", "Excess of 1-RI over people on the original meshes, by face-area ratio (p90/p10):", "",
              "| preset | < 4 | 4 to 10 | >= 10 |", "|---|---|---|---|"]
    for preset, e in report["presets"].items():
        cells = []
        for k in ("< 4", "4 to 10", ">= 10"):
            u = e["uneven"][k]
            cells.append("n/a" if u["excess_over_people"] is None else
                         f"{u['excess_over_people']:+.3f} (n={u['n']})")
        lines.append(f"| {preset} | " + " | ".join(cells) + " |")
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
