"""How much each per-face signal moves when the same surface is re-triangulated.

For each model, a signal is computed on the original mesh and on a variant
made by ``../shared/psb/remesh.py``, the variant's values are carried to the
original's faces (each original face takes the value of the variant face
nearest to its centre), and the mean absolute difference over the faces is
reported, per signal and variant (0 = a property of the surface):

- ``si_one_ring``: the shape index from pymeshlab's per-vertex curvatures
  (the paper's input, averaged over each face's corners);
- ``si_surface``: the shape index of the fixed-scale curvature field
  (``curvature_scale=0.02``);
- ``concave_edge``: the concavity factor ``exp(-20 theta / pi)`` of the most
  concave edge of each face, from the edges' own dihedral angles (the
  default);
- ``concave_surface``: the same factor with the fixed-scale bend
  (``bend_scale=0.006``: the more concave of the edge's angle and the surface's bend).

Usage::

    python benchmarks/signal_invariance.py --original PSB_DIR --variants VARIANTS \\
        --out benchmarks/results/signal_invariance [--ids first2]

``PSB_DIR`` holds ``off/``; ``--ids first2`` takes the first two models of each
category (38), ``all`` every model found.
"""

import argparse
import json
import os
import sys

import numpy as np
from scipy.spatial import cKDTree

from meshlab_spectral.core import dual_graph as dg
from meshlab_spectral.core import shape_index as shp
from meshlab_spectral.core.presets import PRESETS
from meshlab_spectral.core.repair import prepare_mesh
from meshlab_spectral.core.surface_scale import surface_curvature
from meshlab_spectral.meshlab import fileio
from meshlab_spectral.meshlab.curvature import principal_curvatures
from meshlab_spectral.meshlab.meshfile import scan_mesh_file

#: The surface-scale option values measured in docs/results.md.
CURVATURE_SCALE, BEND_SCALE = 0.02, 0.006
SIGNALS = ("si_one_ring", "si_surface", "concave_edge", "concave_surface")


def signals(path):
    """Per-face signals of one mesh file and its face centres."""
    scan = scan_mesh_file(path)
    if scan.problem:
        raise SystemExit(f"{path}: {scan.problem}")
    v, f = scan.vertices, scan.triangles()[0]
    prep = prepare_mesh(v, f, os.path.basename(path))
    v, f, adj, areas = prep.vertices * prep.scale, prep.faces, prep.adjacency, prep.areas
    total = float(areas.sum())
    p = dict(PRESETS["default"], curvature_scale=CURVATURE_SCALE, bend_scale=BEND_SCALE)
    k1, k2 = principal_curvatures(prep.vertices, f)
    k1, k2 = shp.sort_principal_curvatures(k1 / prep.scale, k2 / prep.scale)
    fk1, fk2 = shp.face_principal_curvatures(f, k1, k2)
    theta = dg.dihedral_angles(v, f, adj)
    field = surface_curvature(v, f, adj.edges, theta, p["curvature_scale"] * np.sqrt(total),
                              areas=areas)
    concave = surface_curvature(v, f, adj.edges, np.minimum(theta, 0.0),
                                p["bend_scale"] * np.sqrt(total), areas=areas)
    bend = np.fmin(theta, concave.bend(v, adj.edges))

    def face_factor(angle):
        w = np.exp(-p["concavity"] * np.maximum(-angle, 0.0) / np.pi)
        out = np.ones(f.shape[0])
        np.minimum.at(out, adj.pairs[:, 0], w)
        np.minimum.at(out, adj.pairs[:, 1], w)
        return out

    vals = {"si_one_ring": shp.shape_index(fk1, fk2),
            "si_surface": shp.shape_index(field.k1, field.k2),
            "concave_edge": face_factor(theta),
            "concave_surface": face_factor(bend)}
    back = prep.partner
    return {k: x[back] for k, x in vals.items()}, scan.vertices[scan.triangles()[0]].mean(axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--original", required=True, help="folder with off/{id}.off")
    ap.add_argument("--variants", required=True, help="remesh.py output root")
    ap.add_argument("--out", required=True)
    ap.add_argument("--ids", default="first2")
    ap.add_argument("--variant-names", default="iso,dec,half,local")
    a = ap.parse_args()
    ids = sorted((n[:-4] for n in os.listdir(os.path.join(a.original, "off")) if n.endswith(".off")),
                 key=int)
    if a.ids == "first2":
        ids = [i for i in ids if (int(i) - 1) % 20 < 2]
    elif a.ids != "all":
        ids = a.ids.split(",")
    table = {}
    for mid in ids:
        orig, centres = signals(os.path.join(a.original, "off", f"{mid}.off"))
        for var in a.variant_names.split(","):
            path = os.path.join(a.variants, var, "off", f"{mid}.off")
            if not os.path.exists(path):
                continue
            other, other_centres = signals(path)
            _, near = cKDTree(other_centres).query(centres)
            for name in SIGNALS:
                d = np.abs(other[name][near] - orig[name])
                table.setdefault(var, {}).setdefault(name, []).append(float(np.mean(d)))
        print(mid, flush=True, file=sys.stderr)
    summary = {var: {name: float(np.mean(x)) for name, x in sig.items()}
               for var, sig in table.items()}
    cmd = "python benchmarks/signal_invariance.py " + " ".join(sys.argv[1:])
    lines = [f"Command: `{cmd}` ({len(ids)} models)", "",
             "Mean absolute change per face when the surface is re-triangulated:", "",
             "| signal | " + " | ".join(summary) + " |", "|---|" + "---|" * len(summary)]
    for name in SIGNALS:
        lines.append(f"| {name} | " + " | ".join(f"{summary[v][name]:.3f}" for v in summary) + " |")
    os.makedirs(a.out, exist_ok=True)
    fileio.write_text(os.path.join(a.out, "results.json"),
                      json.dumps({"command": cmd, "summary": summary, "per_model": table}, indent=1))
    fileio.write_text(os.path.join(a.out, "results.md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
