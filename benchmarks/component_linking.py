"""Linking the components of a mesh made of many finely meshed pieces.

Real scans and exports come in pieces: ``N`` spheres (pymeshlab's
``create_sphere(subdiv=S)``), 0.05 apart on a grid, linked the way the default
preset links components (:func:`meshlab_spectral.core.dual_graph.face_links`:
faces of different components within 2 % of the average radius, and every face
of a component under 1 % of the area to its nearest face outside it). With
``--small-every K`` every K-th sphere is half as large (a quarter of the area:
under 1 %, a speck). Prints the faces, the seconds of the linking and the
number of links of each kind.

Usage::

    python benchmarks/component_linking.py --spheres 64 --subdiv 5
    python benchmarks/component_linking.py --spheres 64 --subdiv 5 --small-every 3
"""

import argparse
import time

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--spheres", type=int, default=64)
    p.add_argument("--subdiv", type=int, default=5)
    p.add_argument("--small-every", type=int, default=0)
    a = p.parse_args()
    import pymeshlab

    from meshlab_spectral.core import dual_graph as dg
    from meshlab_spectral.core.repair import prepare_mesh

    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=a.subdiv)
    m = ms.current_mesh()
    v0, f0 = m.vertex_matrix(), m.face_matrix()
    side = int(np.ceil(a.spheres ** (1 / 3)))
    vs, fs = [], []
    for i in range(a.spheres):
        at = np.array([i % side, (i // side) % side, i // (side * side)]) * 2.05
        small = a.small_every and i % a.small_every == 0
        vs.append(v0 * (0.5 if small else 1.0) + at)
        fs.append(f0 + i * len(v0))
    prep = prepare_mesh(np.vstack(vs), np.vstack(fs), "spheres", checksum=False)
    t = time.perf_counter()
    links = dg.face_links(prep.vertices, prep.faces, prep.adjacency, prep.areas)
    seconds = time.perf_counter() - t
    kinds = dict(zip(("edge", "fan", "near", "speck"), np.bincount(links.kind, minlength=4).tolist()))
    print(f"{len(prep.faces)} faces in {a.spheres} spheres: linked in {seconds:.2f} s; links {kinds}")


if __name__ == "__main__":
    main()
