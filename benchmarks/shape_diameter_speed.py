"""The shape diameter of a big mesh (the ``thickness`` option's input): pymeshlab's rays
on the mesh itself against on the vertex-clustered copy ``segment_meshset`` uses above
``SDF_EXACT_MAX_FACES`` faces (cells of a quarter of the averaging radius).

Usage::

    python benchmarks/shape_diameter_speed.py MESH   # e.g. one made by benchmarks/scaling.py
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from meshlab_spectral.core.presets import PRESETS  # noqa: E402
from meshlab_spectral.core.shape_index import face_areas  # noqa: E402
from meshlab_spectral.meshlab.curvature import shape_diameter  # noqa: E402
from meshlab_spectral.meshlab.io import load_meshset, mesh_arrays  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mesh")
    a = ap.parse_args()
    ms = load_meshset(a.mesh)  # (kept: the mesh lives as long as its MeshSet)
    v, f = mesh_arrays(ms.current_mesh(), a.mesh)
    radius = PRESETS["default"]["thickness_scale"] * np.sqrt(face_areas(v, f).sum())
    t = time.perf_counter()
    copy = shape_diameter(v, f, cell=0.25 * radius)
    t_copy = time.perf_counter() - t
    t = time.perf_counter()
    mesh = shape_diameter(v, f, exact_max=np.iinfo(np.int64).max)
    t_mesh = time.perf_counter() - t
    ok = np.isfinite(copy) & np.isfinite(mesh) & (mesh > 0)
    print(f"{len(f)} faces: clustered copy {t_copy:.1f} s, the mesh {t_mesh:.1f} s, "
          f"median relative difference {np.median(np.abs(copy[ok] - mesh[ok]) / mesh[ok]):.3f}")


if __name__ == "__main__":
    main()
