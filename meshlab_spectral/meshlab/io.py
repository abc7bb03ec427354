"""Reading and writing meshes with pymeshlab, with the checks pymeshlab does not make.

- :func:`load_meshset` reads a file and refuses what pymeshlab would mangle
  (out-of-range face indices load silently and crash the next filter;
  NaN/inf vertices are dropped together with their faces).
- :func:`save_meshset` saves the current mesh atomically.
"""

from __future__ import annotations

import os

from ..core.mesh_checks import check_arrays
from ..errors import MeshError
from . import fileio as msio

__all__ = ["load_meshset", "mesh_arrays", "save_meshset"]


def _pymeshlab():
    import pymeshlab

    return pymeshlab


def _exceptions():
    pm = _pymeshlab()
    names = ["PyMeshLabException", "InvalidEnumException", "MissingComponentException",
             "MissingCompactnessException", "InvalidPercentageException"]
    return tuple(getattr(pm, n) for n in names if hasattr(pm, n))


def load_meshset(path):
    """Load a mesh file into a new MeshSet, refusing what pymeshlab would mangle.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    pymeshlab.MeshSet with the mesh as current mesh.

    Raises
    ------
    MeshError
        Missing or unreadable file, no faces, out-of-range face indices,
        NaN/inf vertices (found in the file header / data before pymeshlab
        would silently drop them).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"mesh {path}: no such file")
    header = msio.read_header_counts(path)
    if header is not None and header.problem:
        raise MeshError(f"mesh {path}: {header.problem}")
    pm = _pymeshlab()
    ms = pm.MeshSet()
    try:
        ms.load_new_mesh(path)
    except _exceptions() as exc:
        raise MeshError(f"mesh {path}: pymeshlab cannot read it ({str(exc).strip()})") from None
    m = ms.current_mesh()
    if m.face_number() == 0:
        raise MeshError(f"mesh {path}: has no faces ({m.vertex_number()} vertices): a point "
                        "cloud cannot be segmented")
    check_arrays(m.vertex_matrix(), m.face_matrix(), path)
    # Fewer elements than declared: pymeshlab dropped some (polygons may add faces).
    if header is not None and ((header.n_faces or 0) > m.face_number()
                               or (header.n_vertices or 0) > m.vertex_number()):
        detail = msio.diagnose_off(path) if path.lower().endswith(".off") else None
        raise MeshError(f"mesh {path}: the file declares {header.n_vertices} vertices and "
                        f"{header.n_faces} faces but pymeshlab loaded {m.vertex_number()} and "
                        f"{m.face_number()} (it drops NaN/inf vertices with their faces, so face "
                        f"order would not match the file)" + (f": {detail}" if detail else ""))
    return ms


def mesh_arrays(mesh, name="input"):
    """Vertices and faces of a pymeshlab Mesh, validated.

    Returns
    -------
    vertices : (n_vertices, 3) float64 array
    faces : (n_faces, 3) int64 array
    """
    if mesh.face_number() == 0:
        raise MeshError(f"mesh {name}: has no faces ({mesh.vertex_number()} vertices): a point "
                        "cloud cannot be segmented")
    return check_arrays(mesh.vertex_matrix(), mesh.face_matrix(), name)


def save_meshset(ms, path, *, overwrite=True, **save_options):
    """Save the current mesh atomically (temporary file in the same folder, then rename).

    PLY keeps face quality and colour (``save_face_quality``/``save_face_color``
    are on by default); OFF keeps per-face colour; OBJ keeps colour only via
    materials; STL keeps neither. Custom attributes are written to PLY with
    ``__ca_fs__{name}=True`` options.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    path : str or os.PathLike, its extension selects the format.
    overwrite : bool, refuse an existing file when False.
    **save_options : passed to ``save_current_mesh``.
    """
    path = os.fspath(path)
    if not overwrite and os.path.exists(path):
        raise FileExistsError(f"{path} exists (pass overwrite=True to replace it)")

    def write(tmp):
        try:
            ms.save_current_mesh(tmp, **save_options)
        except _exceptions() as exc:
            raise MeshError(f"cannot save {path}: {str(exc).strip()}") from None

    msio.atomic_write(path, write, keep_suffix=True)

