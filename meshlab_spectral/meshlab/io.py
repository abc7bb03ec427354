"""Reading and writing meshes with pymeshlab, with the checks pymeshlab does not make.

- :func:`load_mesh_file` / :func:`load_meshset` read a file after checking its
  content with :mod:`.meshfile` (pymeshlab's loader damages the heap on faces
  that index missing vertices, and drops NaN/inf vertices with their faces),
  and verify what pymeshlab loaded against the file.
- :func:`save_meshset` saves the current mesh atomically.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.mesh_checks import check_arrays
from ..errors import InputNotFoundError, MeshError
from . import fileio as msio
from .meshfile import UP_COMMENT, MeshFileScan, scan_mesh_file
from ..core.reprs import ShortRepr

if TYPE_CHECKING:
    import pymeshlab

    from .._types import NDArray, PathLike

__all__ = ["LoadedMesh", "load_mesh_file", "load_meshset", "mesh_arrays", "save_meshset",
           "keep_cwd"]


def _pymeshlab():
    """pymeshlab (imported on first use). Registers nothing: the package's MeshSet method is
    bound in one place, when ``meshlab_spectral`` and pymeshlab are both imported
    (``meshlab_spectral/__init__.py``)."""
    import pymeshlab

    return pymeshlab


def _exceptions():
    pm = _pymeshlab()
    names = ["PyMeshLabException", "InvalidEnumException", "MissingComponentException",
             "MissingCompactnessException", "InvalidPercentageException"]
    return tuple(getattr(pm, n) for n in names if hasattr(pm, n))


@dataclass(repr=False)
class LoadedMesh(ShortRepr):
    """A mesh file loaded into a new MeshSet, with what the file itself declares.

    Attributes
    ----------
    meshset : pymeshlab.MeshSet, the mesh is its current mesh.
    path : str, absolute path of the file.
    scan : MeshFileScan or None (a format :mod:`.meshfile` does not read).
    face_of_triangle : (n_triangles,) int64 array or None
        Input face of every loaded triangle when the file has polygons
        (pymeshlab triangulates them); None when the loaded faces are the
        file's faces one for one.
    notes : list of str, what was found and done while loading.
    """

    meshset: pymeshlab.MeshSet
    path: str
    scan: MeshFileScan | None
    face_of_triangle: np.ndarray | None
    notes: list

    @property
    def n_input_faces(self):
        if self.scan is not None:
            return self.scan.n_faces
        return self.meshset.current_mesh().face_number()

    def input_labels(self, labels):
        """Labels per face of the file (one per polygon) from labels per loaded triangle.

        Parameters
        ----------
        labels : (n_triangles,) int array, made constant per polygon by
            segmenting with ``face_groups=face_of_triangle``.

        Returns
        -------
        (n_input_faces,) int64 array.
        """
        labels = np.asarray(labels, np.int64)
        if self.face_of_triangle is None:
            return labels
        out = np.empty(self.n_input_faces, np.int64)
        out[self.face_of_triangle] = labels
        return out


class keep_cwd:
    """Restore the working directory on exit: a failed pymeshlab load changes it
    to the failed file's folder, which would move every later relative path."""

    def __enter__(self):
        self.cwd = os.getcwd()
        return self

    def __exit__(self, *exc):
        if os.getcwd() != self.cwd:
            os.chdir(self.cwd)
        return False


def load_mesh_file(path: PathLike) -> LoadedMesh:
    """Load a mesh file, checking its content before pymeshlab reads it.

    OFF, PLY, OBJ and STL files are parsed with numpy first
    (:func:`~.meshfile.scan_mesh_file`): faces indexing missing vertices and
    NaN/inf coordinates are refused before pymeshlab, whose loader writes
    past its vertex array on the former and silently drops the latter with
    their faces. After loading, the faces pymeshlab holds are compared with
    the file's: the same triangles in the same order, or, for polygons, one
    fan of triangles per polygon (``face_of_triangle``). STL files are built
    from their own triangles (pymeshlab's STL reader drops zero-area facets)
    with coincident corners welded. Other formats are loaded as pymeshlab
    reads them and checked afterwards.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    LoadedMesh

    Raises
    ------
    MeshError naming the file: missing, unreadable, malformed, no faces,
    out-of-range indices, NaN/inf coordinates, or faces pymeshlab misread.
    """
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        raise InputNotFoundError(f"mesh {path} is a folder, not a mesh file (batch segments "
                                 "every mesh of a folder)")
    if not os.path.isfile(path):
        raise InputNotFoundError(f"mesh {path}: no such file")
    if not os.access(path, os.R_OK):
        raise MeshError(f"mesh {path}: permission denied")
    scan = scan_mesh_file(path)
    if scan is not None:
        if scan.problem:
            raise MeshError(f"mesh {path}: {scan.problem}")
        if scan.n_faces == 0:
            raise MeshError(f"mesh {path}: has no faces ({scan.n_vertices} vertices): a point "
                            "cloud cannot be segmented")
    pm = _pymeshlab()
    ms = pm.MeshSet()
    notes: list = []
    if scan is not None and scan.format == "stl":
        v, f = _weld(scan.vertices, scan.face_indices.reshape(-1, 3))
        ms.add_mesh(pm.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32)),
                    os.path.basename(path))
        return LoadedMesh(ms, path, scan, None, notes)
    try:
        with keep_cwd(), _ascii_alias(path) as readable:
            ms.load_new_mesh(readable)
    except _exceptions() as exc:
        raise MeshError(f"mesh {path}: pymeshlab cannot read it ({str(exc).strip()})") from None
    m = ms.current_mesh()
    if m.face_number() == 0:
        raise MeshError(f"mesh {path}: has no faces ({m.vertex_number()} vertices): a point "
                        "cloud cannot be segmented")
    face_of_triangle = None
    if scan is not None:
        try:
            face_of_triangle = _match_faces(scan, m, path)
        except MeshError:
            if scan.format != "off" or scan.is_triangle_mesh:
                raise
            # pymeshlab's OFF reader gives polygons of 5+ corners the corners of another
            # face; the file itself is fine: triangulate it here (a fan per polygon, as
            # pymeshlab does with quads) and hand pymeshlab the triangles.
            tri, face_of_triangle = scan.triangles()
            ms = pm.MeshSet()
            ms.add_mesh(pm.Mesh(vertex_matrix=scan.vertices, face_matrix=tri.astype(np.int32)),
                        os.path.basename(path))
            m = ms.current_mesh()
            notes.append("pymeshlab's OFF reader misreads polygons of 5 or more corners: the "
                         "polygons were triangulated from the file instead (vertex colours and "
                         "other OFF extras are not kept)")
        if face_of_triangle is not None:
            notes.append(f"{int((scan.face_sizes > 3).sum())} of {scan.n_faces} faces are "
                         f"polygons, triangulated into {m.face_number()} triangles; each input "
                         "face gets the label of its triangles")
    else:
        check_arrays(m.vertex_matrix(), m.face_matrix(), path)
    return LoadedMesh(ms, path, scan, face_of_triangle, notes)


@contextlib.contextmanager
def _ascii_alias(path):
    """An ASCII path to the file: pymeshlab mangles non-ASCII paths under a
    non-UTF-8 locale (its Qt codec is fixed at start-up). The alias folder also
    links the file's ASCII-named siblings, so an OBJ finds its materials."""
    if path.isascii():
        yield path
        return
    work = tempfile.mkdtemp(prefix="mls-load-")
    try:
        folder = os.path.dirname(path)
        for sibling in os.listdir(folder):
            if sibling.isascii():
                os.symlink(os.path.join(folder, sibling), os.path.join(work, sibling))
        alias = os.path.join(work, "mesh-alias" + os.path.splitext(path)[1])
        os.symlink(path, alias)
        yield alias
    finally:
        shutil.rmtree(work, ignore_errors=True)


def load_meshset(path: PathLike) -> pymeshlab.MeshSet:
    """Load a mesh file into a new MeshSet (see :func:`load_mesh_file` for the checks).

    Returns
    -------
    pymeshlab.MeshSet with the mesh as current mesh.
    """
    return load_mesh_file(path).meshset


def _weld(vertices, faces):
    """Merge vertices at exactly the same position (an STL triangle soup)."""
    uniq, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return uniq, inverse.ravel()[faces]


def _match_faces(scan, mesh, path):
    """Check pymeshlab's faces against the file's; the polygon map, or None if 1:1."""
    nv, nf = mesh.vertex_number(), mesh.face_number()
    if nv != scan.n_vertices:
        raise MeshError(f"mesh {path}: the file has {scan.n_vertices} vertices but pymeshlab "
                        f"loaded {nv}")
    faces = mesh.face_matrix()
    if scan.is_triangle_mesh:
        if nf != scan.n_faces or not np.array_equal(faces, scan.face_indices.reshape(-1, 3)):
            raise MeshError(f"mesh {path}: the file has {scan.n_faces} triangles but pymeshlab "
                            f"loaded {nf} different ones (face order would not match the file)")
        return None
    if nf != scan.n_triangles:
        raise MeshError(f"mesh {path}: {scan.n_faces} faces ({scan.n_triangles} triangles once "
                        f"triangulated) but pymeshlab loaded {nf} triangles: it misread the "
                        "polygons; triangulate the file first")
    _, owner = scan.triangles()
    # Each loaded triangle must use only corners of the polygon it is mapped to.
    n = np.int64(scan.n_vertices)
    corners = np.repeat(np.arange(scan.n_faces, dtype=np.int64), scan.face_sizes) * n \
        + scan.face_indices
    inside = np.isin(owner[:, None] * n + faces.astype(np.int64), corners)
    if not inside.all():
        bad = int(owner[~inside.all(axis=1)][0])
        raise MeshError(f"mesh {path}: pymeshlab misread polygon face {bad} (its triangles use "
                        "other vertices); triangulate the file first")
    return owner


def mesh_arrays(mesh: pymeshlab.Mesh, name: str = "input") -> tuple[NDArray, NDArray]:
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


def save_meshset(ms: pymeshlab.MeshSet, path: PathLike, *, overwrite: bool = True,
                 up: str | None = None, **save_options) -> None:
    """Save the current mesh atomically, with its companion files.

    pymeshlab writes into a private folder beside the target, under the
    target's own file name (so an OBJ's ``mtllib`` line names the final
    ``.mtl``); companion files named after the output (``out.obj.mtl``) are
    moved next to it first and the mesh file last, each atomically. Other
    files pymeshlab writes there (texture images) are added only where no
    file of that name exists, never replaced. Non-ASCII paths, which
    pymeshlab mangles under a non-UTF-8 locale, go through an ASCII name.

    PLY keeps face quality and colour (``save_face_quality``/``save_face_color``
    are on by default); OFF keeps per-face colour; OBJ keeps colour only via
    materials; STL keeps neither. Custom attributes are written to PLY with
    ``__ca_fs__{name}=True`` options.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    path : str or os.PathLike, its extension selects the format.
    overwrite : bool, refuse an existing file when False.
    up : {"x", "y", "z"}, optional: the up axis of the mesh (its input's), kept in a PLY
        output as ``comment up_axis A`` (see :func:`.meshfile.up_axis_for`).
    **save_options : passed to ``save_current_mesh``.
    """
    path = os.path.abspath(os.fspath(path))
    if not overwrite and os.path.exists(path):
        raise FileExistsError(f"{path} exists; pass --overwrite (overwrite=True) to replace it")
    folder, name = os.path.split(path)
    os.makedirs(folder, exist_ok=True)
    msio.remove_stale_temporaries(path)
    ascii_name = name if name.isascii() else "mesh" + os.path.splitext(name)[1]
    if path.isascii():
        work = tempfile.mkdtemp(prefix=msio.temp_prefix(path), dir=folder)
    else:
        work = tempfile.mkdtemp(prefix="mls-save-")
    try:
        try:
            ms.save_current_mesh(os.path.join(work, ascii_name), **save_options)
        except _exceptions() as exc:
            if _no_space_left(work):
                # pymeshlab says only "Output Stream Error"; its partial file filled the disk.
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), path) from None
            raise MeshError(f"cannot save {path}: {str(exc).strip()}") from None
        written = sorted(os.listdir(work))
        if ascii_name not in written:
            raise MeshError(f"cannot save {path}: pymeshlab wrote no file")
        if up is not None and ascii_name.lower().endswith(".ply"):
            _add_ply_comment(os.path.join(work, ascii_name), f"{UP_COMMENT} {up}")
        if ascii_name != name and ascii_name.lower().endswith(".obj"):
            _rename_mtllib(os.path.join(work, ascii_name), ascii_name, name)
        for extra in written:
            if extra == ascii_name:
                continue
            final = name + extra[len(ascii_name):] if extra.startswith(ascii_name) else extra
            target = os.path.join(folder, final)
            if final.startswith(name):
                msio.atomic_move(os.path.join(work, extra), target, overwrite=overwrite)
            elif not os.path.exists(target):
                msio.atomic_move(os.path.join(work, extra), target, overwrite=False)
        msio.atomic_move(os.path.join(work, ascii_name), path, overwrite=overwrite)
    finally:
        shutil.rmtree(work, ignore_errors=True)


#: A writer that failed with less than this free beside its partial output ran out of space.
_FULL_BYTES = 1 << 20


def _no_space_left(folder):
    """Whether the file system of ``folder`` is (nearly) full, asked right after a failed write."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):  # AttributeError: no statvfs on Windows
        return False
    return st.f_bavail * st.f_frsize < _FULL_BYTES


def _add_ply_comment(ply_path, text):
    """Insert ``comment {text}`` after the ``format`` line of a PLY file pymeshlab wrote."""
    with open(ply_path, "rb") as fh:
        data = fh.read()
    end = data.index(b"end_header")
    fmt = data.index(b"\n", data.index(b"format", 0, end)) + 1
    with open(ply_path, "wb") as fh:
        fh.write(data[:fmt] + b"comment " + text.encode("ascii") + b"\n" + data[fmt:])


def _rename_mtllib(obj_path, old, new):
    """Point an OBJ's ``mtllib`` line at the companion of its final name."""
    with open(obj_path, "rb") as fh:
        data = fh.read()
    data = data.replace(f"mtllib ./{old}.mtl".encode(), f"mtllib ./{new}.mtl".encode(), 1)
    data = data.replace(f"mtllib {old}.mtl".encode(), f"mtllib {new}.mtl".encode(), 1)
    with open(obj_path, "wb") as fh:
        fh.write(data)
