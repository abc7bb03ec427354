"""What ``meshlab-spectral info`` reports about a mesh: counts, and what segmentation would
repair (:mod:`.repair`) or refuse (:mod:`.mesh_checks`). Above both: it runs them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from .dual_graph import face_adjacency, similarity_matrix
from .mesh_checks import check_arrays, unit_scale
from .repair import prepare_mesh
from .shape_index import face_areas

__all__ = ["MeshReport", "mesh_report"]


@dataclass(frozen=True)
class MeshReport:
    """What ``meshlab-spectral info`` prints about a mesh."""

    n_vertices: int
    n_faces: int
    n_components: int
    n_boundary_edges: int
    n_nonmanifold_edges: int
    n_zero_area_faces: int
    n_unreferenced_vertices: int
    repairs: tuple
    problems: tuple

    def as_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def mesh_report(vertices, faces, name="input"):
    """Describe a mesh: counts, and what segmentation would repair or refuse (never raises).

    Returns
    -------
    MeshReport; ``repairs`` says what the working copy would fix, ``problems``
    what makes segmentation impossible.
    """
    from scipy.sparse.csgraph import connected_components

    try:
        v, f = check_arrays(vertices, faces, name)
    except MeshError as exc:
        v = np.asarray(vertices)
        return MeshReport(int(v.shape[0]) if v.ndim == 2 else 0, int(np.asarray(faces).size // 3),
                          0, 0, 0, 0, 0, (), (str(exc),))
    areas = face_areas(v * unit_scale(v), f)
    zero = int((areas <= 1e-14 * max(areas.sum(), np.finfo(float).tiny)).sum())
    adj = face_adjacency(f)
    a = similarity_matrix(adj, np.ones(adj.pairs.shape[0]), f.shape[0])
    n_comp = connected_components(a, directed=False)[0]
    unref = int(v.shape[0] - np.flatnonzero(np.bincount(f.ravel(), minlength=v.shape[0])).size)
    repairs: tuple = ()
    problems: tuple = ()
    try:
        repairs = tuple(prepare_mesh(v, f, name, checksum=False).notes)
    except MeshError as exc:
        problems = (str(exc),)
    return MeshReport(int(v.shape[0]), int(f.shape[0]), int(n_comp), int(adj.n_boundary_edges),
                      int(adj.nonmanifold_edges.shape[0]), zero, unref, repairs, problems)
