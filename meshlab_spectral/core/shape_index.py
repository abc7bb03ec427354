"""Stage 1: principal curvatures -> per-face shape index and curvedness.

Sign convention
---------------
Input curvatures follow pymeshlab: with outward normals the mean curvature
is positive on a convex sphere (pymeshlab's own "Shape Index" output is
about +1 there). The paper (Rajaallah et al. 2014) uses the Dorai & Jain
scale, on which the hyperbolic band (0.25, 0.5] is the *concave* side of the
saddles: the "saddle rut" regions with a dominant negative curvature, where
parts meet (the minima rule). To make that band mean what the paper means we
evaluate the paper's formula on curvatures measured with the opposite sign
(positive = concave), which gives, for pymeshlab curvatures k1 >= k2::

    SI = 1/2 + (1/pi) * atan2(k1 + k2, k1 - k2)        in [0, 1]

    SI = 0     concave spherical cup        SI = 0.75  convex cylinder (ridge)
    SI = 0.25  concave cylinder (rut)       SI = 1     convex spherical cap
    SI = 0.5   symmetric saddle

so ``SI == (1 + pymeshlab_shape_index) / 2``. ``atan2`` makes umbilic points
(k1 == k2) well defined. Curvedness ``C = sqrt((k1**2 + k2**2) / 2)`` (units:
1 / length). A face is *flat* when ``C * R < flat_threshold`` where ``R`` is
the mesh's average radius (:func:`mesh_scale`); its shape index is
undefined (NaN). The default threshold 0.05 marks as flat the faces whose
radius of curvature exceeds 20 average radii, i.e. planar to the eye at the
scale of the whole object.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .chunks import by_rows

if TYPE_CHECKING:
    from .._types import ArrayLike, Floats, NDArray

__all__ = [
    "sort_principal_curvatures",
    "face_principal_curvatures",
    "corner_mean",
    "shape_index",
    "curvedness",
    "face_areas",
    "mesh_scale",
    "flat_faces",
    "DEFAULT_FLAT_THRESHOLD",
]

DEFAULT_FLAT_THRESHOLD = 0.05


def sort_principal_curvatures(ka: ArrayLike, kb: ArrayLike) -> tuple[Floats, Floats]:
    """Order two principal curvature arrays as ``k1 >= k2``.

    pymeshlab's "Min Curvature" and "Max Curvature" outputs are the two
    stored values, not sorted, so they are sorted here element-wise.

    Parameters
    ----------
    ka, kb : (n,) array_like of float
        The two principal curvatures per vertex (1 / length), any order.

    Returns
    -------
    k1, k2 : (n,) ndarray of float64
        Maximum and minimum principal curvature.
    """
    ka = np.asarray(ka, dtype=np.float64)
    kb = np.asarray(kb, dtype=np.float64)
    if ka.shape != kb.shape:
        raise ValueError(f"curvature arrays differ in shape: {ka.shape} vs {kb.shape}")
    return np.maximum(ka, kb), np.minimum(ka, kb)


def face_principal_curvatures(faces: ArrayLike, k1: ArrayLike,
                              k2: ArrayLike) -> tuple[Floats, Floats]:
    """Per-face principal curvatures: the mean over the face's three vertices.

    Parameters
    ----------
    faces : (n_faces, 3) int array
    k1, k2 : (n_vertices,) float arrays, sorted so that ``k1 >= k2``.

    Returns
    -------
    fk1, fk2 : (n_faces,) float64 arrays, still ``fk1 >= fk2``.
    """
    faces = np.asarray(faces)
    return (corner_mean(np.asarray(k1, np.float64), faces),
            corner_mean(np.asarray(k2, np.float64), faces))


def corner_mean(values: np.ndarray, faces: np.ndarray) -> Floats:
    """The mean of a per-vertex quantity (n_vertices,) or (n_vertices, d) over each
    face's three corners: (n_faces,) or (n_faces, d).

    Summed corner by corner, as ``values[faces].mean(axis=1)`` sums them (the same
    bits), without its (n_faces, 3, d) gather and slow middle-axis reduction (3x).
    """
    return (values[faces[:, 0]] + values[faces[:, 1]] + values[faces[:, 2]]) / 3.0


def shape_index(k1: ArrayLike, k2: ArrayLike) -> Floats:
    """Shape index in [0, 1] on the paper's scale (1 = convex cap, see module doc).

    Parameters
    ----------
    k1, k2 : (n,) float arrays, ``k1 >= k2``, pymeshlab sign convention
        (positive mean curvature on a convex sphere).

    Returns
    -------
    (n,) float64 array in [0, 1].
    """
    k1 = np.asarray(k1, np.float64)
    k2 = np.asarray(k2, np.float64)
    # The paper's 1/2 - atan((K1+K2)/(K1-K2))/pi with K = -k (concave positive),
    # K1 = -k2, K2 = -k1; atan2 handles K1 == K2 without division.
    return 0.5 + np.arctan2(k1 + k2, np.abs(k1 - k2)) / np.pi


def curvedness(k1: ArrayLike, k2: ArrayLike) -> Floats:
    """Curvedness ``sqrt((k1**2 + k2**2) / 2)`` (1 / length), shape (n,)."""
    k1 = np.asarray(k1, np.float64)
    k2 = np.asarray(k2, np.float64)
    return np.sqrt(0.5 * (k1 * k1 + k2 * k2))


def face_areas(vertices: ArrayLike, faces: ArrayLike) -> Floats:
    """Triangle areas, shape (n_faces,), in squared mesh units."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)

    def area(rows):
        g = f[rows]
        return 0.5 * np.linalg.norm(np.cross(v[g[:, 1]] - v[g[:, 0]], v[g[:, 2]] - v[g[:, 0]]),
                                    axis=1)

    return by_rows(area, f.shape[0])


def face_centers(vertices: ArrayLike, faces: ArrayLike) -> Floats:
    """Face centroids (the mean of the three corners), shape (n_faces, 3)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    return by_rows(lambda rows: corner_mean(v, f[rows]), f.shape[0])


def mesh_scale(vertices: ArrayLike, faces: ArrayLike, areas: ArrayLike | None = None,
               centers: ArrayLike | None = None) -> float:
    """Average radius: area-weighted mean distance of the surface to its centroid.

    This is the normalisation the Princeton benchmark uses for the Cut
    Discrepancy, and the length scale for the flatness rule here.

    Parameters
    ----------
    vertices : (n_vertices, 3) float array
    faces : (n_faces, 3) int array
    areas : (n_faces,) float array, optional (computed when omitted)
    centers : (n_faces, 3) float array, optional (:func:`face_centers`, computed when omitted)

    Returns
    -------
    float, in mesh units (> 0 for a non-degenerate mesh).
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    areas = face_areas(v, f) if areas is None else np.asarray(areas, np.float64)
    centers = face_centers(v, f) if centers is None else np.asarray(centers, np.float64)
    total = areas.sum()
    centroid = (centers * areas[:, None]).sum(axis=0) / total
    return float((np.linalg.norm(centers - centroid, axis=1) * areas).sum() / total)


def flat_faces(curv: ArrayLike, scale: float,
               threshold: float = DEFAULT_FLAT_THRESHOLD) -> NDArray[np.bool_]:
    """Faces whose curvedness is negligible at the mesh's scale.

    Parameters
    ----------
    curv : (n_faces,) float array, curvedness (1 / length).
    scale : float, mesh average radius (length), see :func:`mesh_scale`.
    threshold : float, dimensionless; flat when ``curv * scale < threshold``.

    Returns
    -------
    (n_faces,) bool array.
    """
    return np.asarray(curv) * float(scale) < float(threshold)
