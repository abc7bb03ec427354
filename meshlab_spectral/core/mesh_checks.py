"""Input validation of triangle meshes (numpy only).

Each check raises :class:`~meshlab_spectral.errors.MeshError` with the mesh's
name, the counts and the first offending indices, before any numerical or
pymeshlab code sees the data (pymeshlab segfaults on out-of-range faces).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dual_graph import face_adjacency
from ..errors import MeshError
from .shape_index import face_areas

__all__ = ["MeshCheck", "MeshReport", "check_arrays", "check_mesh", "mesh_report", "unit_scale"]


def _first(idx, n=5):
    idx = np.asarray(idx).ravel()[:n]
    return ", ".join(str(int(i)) for i in idx)


def check_arrays(vertices, faces, name="input"):
    """Validate shapes, dtypes, finiteness and index range.

    Parameters
    ----------
    vertices : (n_vertices, 3) array_like of float
    faces : (n_faces, 3) array_like of int
    name : str, used in messages (a file path or "input").

    Returns
    -------
    vertices : (n_vertices, 3) float64 array
    faces : (n_faces, 3) int64 array
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"mesh {name}: vertices must have shape (n, 3), got {v.shape}")
    if f.size == 0:
        raise MeshError(f"mesh {name}: has no faces ({v.shape[0]} vertices): a point cloud "
                        "cannot be segmented")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"mesh {name}: faces must be triangles with shape (n, 3), got {f.shape}")
    if not np.issubdtype(v.dtype, np.number):
        raise MeshError(f"mesh {name}: vertex coordinates are not numbers ({v.dtype})")
    if not np.issubdtype(f.dtype, np.integer):
        if np.issubdtype(f.dtype, np.floating) and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
            f = f.astype(np.int64)
        else:
            raise MeshError(f"mesh {name}: face indices are not integers ({f.dtype})")
    v = v.astype(np.float64, copy=False)
    f = f.astype(np.int64, copy=False)
    bad_v = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad_v.size:
        raise MeshError(f"mesh {name}: {bad_v.size} of {v.shape[0]} vertices have NaN or inf "
                        f"coordinates (first: {_first(bad_v)})")
    bad_f = np.flatnonzero(np.any((f < 0) | (f >= v.shape[0]), axis=1))
    if bad_f.size:
        raise MeshError(f"mesh {name}: {bad_f.size} of {f.shape[0]} faces index missing vertices "
                        f"(valid 0..{v.shape[0] - 1}; first bad faces: {_first(bad_f)})")
    return v, f


def unit_scale(vertices):
    """A power of two bringing the largest absolute coordinate into [0.5, 1).

    Geometry computed on ``vertices * unit_scale(vertices)`` cannot overflow
    or underflow (areas of a mesh at 1e306 are inf in float64), and because
    scaling by a power of two is exact, every scale-free quantity (the labels)
    is bit-identical to what the original coordinates would give.
    """
    top = float(np.abs(vertices).max()) if np.size(vertices) else 0.0
    if top == 0.0:
        return 1.0
    return float(np.ldexp(1.0, -int(np.frexp(top)[1])))


@dataclass(frozen=True)
class MeshCheck:
    """A validated triangle mesh, in the units the numerical core works in.

    Attributes
    ----------
    vertices : (n_vertices, 3) float64 array, as given.
    faces : (n_faces, 3) int64 array
    adjacency : FaceAdjacency
    areas : (n_faces,) float64 array, areas of the mesh scaled by ``scale``.
    scale : float, :func:`unit_scale` of the vertices.
    """

    vertices: np.ndarray
    faces: np.ndarray
    adjacency: object
    areas: np.ndarray
    scale: float

    def matches(self, vertices, faces):
        """Whether this check was made for these very arrays (O(n) comparison)."""
        v, f = np.asarray(vertices), np.asarray(faces)
        return (v.shape == self.vertices.shape and f.shape == self.faces.shape
                and np.array_equal(f, self.faces) and np.array_equal(v, self.vertices))


def check_mesh(vertices, faces, name="input", allow_nonmanifold=False, allow_degenerate=False):
    """Validate a triangle mesh for segmentation and return its face adjacency.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    name : str, used in messages.
    allow_nonmanifold : bool
        Accept edges shared by three or more faces (they then link no faces).
    allow_degenerate : bool
        Accept zero-area faces.

    Returns
    -------
    MeshCheck
    """
    v, f = check_arrays(vertices, faces, name)
    scale = unit_scale(v)
    areas = face_areas(v * scale, f)
    total = areas.sum()
    if not allow_degenerate:
        zero = np.flatnonzero(areas <= 1e-14 * max(total, np.finfo(float).tiny))
        if zero.size:
            raise MeshError(f"mesh {name}: {zero.size} of {f.shape[0]} faces have zero area "
                            f"(first: {_first(zero)}); remove them, e.g. with pymeshlab's "
                            "meshing_remove_null_faces")
    adj = face_adjacency(f)
    if adj.nonmanifold_edges.shape[0] and not allow_nonmanifold:
        e = adj.nonmanifold_edges[0]
        raise MeshError(f"mesh {name}: {adj.nonmanifold_edges.shape[0]} non-manifold edges "
                        f"(shared by 3+ faces; first: vertices {e[0]}-{e[1]}); pymeshlab's "
                        "curvature filter refuses such meshes; pass repair=True to repair a copy "
                        "with meshing_repair_non_manifold_edges")
    return MeshCheck(v, f, adj, areas, scale)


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
    problems: tuple

    def as_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def mesh_report(vertices, faces, name="input"):
    """Describe a mesh and list what would block segmentation (never raises on geometry).

    Returns
    -------
    MeshReport
    """
    from scipy.sparse.csgraph import connected_components

    from .dual_graph import similarity_matrix

    problems = []
    try:
        v, f = check_arrays(vertices, faces, name)
    except MeshError as exc:
        v = np.asarray(vertices)
        return MeshReport(int(v.shape[0]) if v.ndim == 2 else 0, int(np.asarray(faces).size // 3),
                          0, 0, 0, 0, 0, (str(exc),))
    areas = face_areas(v, f)
    zero = int((areas <= 1e-14 * max(areas.sum(), np.finfo(float).tiny)).sum())
    adj = face_adjacency(f)
    a = similarity_matrix(adj, np.ones(adj.pairs.shape[0]), f.shape[0])
    n_comp = connected_components(a, directed=False)[0]
    unref = int(v.shape[0] - np.unique(f).size)
    if zero:
        problems.append(f"{zero} zero-area faces")
    if adj.nonmanifold_edges.shape[0]:
        problems.append(f"{adj.nonmanifold_edges.shape[0]} non-manifold edges "
                        "(the curvature filter refuses them; use repair=True)")
    return MeshReport(int(v.shape[0]), int(f.shape[0]), int(n_comp), int(adj.n_boundary_edges),
                      int(adj.nonmanifold_edges.shape[0]), zero, unref, tuple(problems))
