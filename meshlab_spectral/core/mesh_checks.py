"""Input validation of triangle meshes (numpy only).

:func:`check_arrays` raises :class:`~meshlab_spectral.errors.MeshError` with
the mesh's name, the counts and the first offending indices, before any
numerical or pymeshlab code sees the data (pymeshlab segfaults on
out-of-range faces). Defects a mesh can be segmented despite are handled by
:mod:`.repair`; :func:`.mesh_report.mesh_report` describes both.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshError
from .chunks import index_dtype

__all__ = ["check_arrays", "unit_scale"]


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
    faces : (n_faces, 3) int32 array (int64 beyond 2**31 - 1 vertices)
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
    bad_v = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad_v.size:
        raise MeshError(f"mesh {name}: {bad_v.size} of {v.shape[0]} vertices have NaN or inf "
                        f"coordinates (first: {_first(bad_v)})")
    bad_f = np.flatnonzero(np.any((f < 0) | (f >= v.shape[0]), axis=1))
    if bad_f.size:
        raise MeshError(f"mesh {name}: {bad_f.size} of {f.shape[0]} faces index missing vertices "
                        f"(valid 0..{v.shape[0] - 1}; first bad faces: {_first(bad_f)})")
    # Checked in the input's own integer type (an int64 copy would be 24 bytes per face).
    return v, f.astype(index_dtype(v.shape[0]), copy=False)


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
