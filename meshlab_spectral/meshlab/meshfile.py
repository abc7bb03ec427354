"""What a mesh file declares, read with numpy before pymeshlab sees it.

pymeshlab's loaders trust their input: an OFF or PLY face that indexes a
missing vertex loads silently while the loader's normal update writes past
the vertex array (heap damage that crashes the process later, far from the
file: measured with valgrind), and vertices with NaN/inf coordinates are
dropped together with their faces, which renumbers the faces. So every file
is scanned first: :func:`scan_mesh_file` parses the vertex coordinates and
the polygon faces of OFF, PLY (ASCII and binary), OBJ and STL files and
reports the first problem; only a clean file is handed to pymeshlab, and
what pymeshlab then loaded is compared with what the file declares.

numpy only (no pymeshlab).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["MeshFileScan", "scan_mesh_file", "MESH_FORMATS", "up_axis_for", "UP_COMMENT"]

MESH_FORMATS = (".ply", ".off", ".obj", ".stl")

#: Formats whose convention is y up (OBJ, glTF, COLLADA, X3D/VRML); others
#: (PLY, OFF, STL, the Princeton benchmark's meshes) are z up unless they say otherwise.
Y_UP_FORMATS = (".obj", ".gltf", ".glb", ".dae", ".x3d", ".wrl", ".fbx")

#: The PLY header comment in which the package's outputs keep their input's up axis
#: (``comment up_axis y``): a y-up OBJ segmented into a PLY stays y up for the viewers.
UP_COMMENT = "up_axis"


def up_axis_for(path):
    """The up axis of a mesh file: ``"x"``, ``"y"`` or ``"z"``.

    A PLY's ``comment up_axis A`` line wins (the package writes one into its outputs);
    otherwise the format's convention (:data:`Y_UP_FORMATS` are y up, the rest z up).
    """
    ext = os.path.splitext(str(path))[1].lower()
    if ext == ".ply":
        try:
            with open(path, "rb") as fh:
                for _ in range(200):  # the header's first lines
                    parts = fh.readline().decode("ascii", "replace").split()
                    if parts[:1] == ["end_header"]:
                        break
                    if parts[:2] == ["comment", UP_COMMENT] and len(parts) > 2 \
                            and parts[2] in ("x", "y", "z"):
                        return parts[2]
        except OSError:
            pass
    return "y" if ext in Y_UP_FORMATS else "z"


@dataclass
class MeshFileScan:
    """The content of a mesh file as the file itself states it.

    Attributes
    ----------
    format : str, ``"off"``, ``"ply"``, ``"obj"`` or ``"stl"``.
    vertices : (n_vertices, 3) float64 array (for STL: three per facet, unwelded).
    face_sizes : (n_faces,) int64 array, corners of each face (3 for triangles).
    face_indices : (face_sizes.sum(),) int64 array, 0-based vertex indices of
        every face, concatenated in file order.
    problem : str or None, the first thing wrong with the file (None = clean).
    """

    format: str
    vertices: np.ndarray
    face_sizes: np.ndarray
    face_indices: np.ndarray
    problem: str | None = None

    @property
    def n_vertices(self):
        return int(self.vertices.shape[0])

    @property
    def n_faces(self):
        return int(self.face_sizes.size)

    @property
    def n_triangles(self):
        """Triangles after a fan triangulation of every polygon."""
        return int(np.maximum(self.face_sizes - 2, 0).sum())

    @property
    def is_triangle_mesh(self):
        return bool(np.all(self.face_sizes == 3))

    def triangles(self):
        """Fan triangulation ``(v0, v_i, v_i+1)`` of every face, in file order.

        Returns
        -------
        faces : (n_triangles, 3) int64 array
        face_of_triangle : (n_triangles,) int64 array, the input face of each triangle.
        """
        sizes = self.face_sizes
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        n_tri = np.maximum(sizes - 2, 0)
        owner = np.repeat(np.arange(sizes.size, dtype=np.int64), n_tri)
        # position of each triangle inside its polygon: 0..n_tri-1
        first_tri = np.concatenate([[0], np.cumsum(n_tri)[:-1]])
        k = np.arange(owner.size) - np.repeat(first_tri, n_tri)
        base = starts[owner]
        idx = self.face_indices
        tri = np.stack([idx[base], idx[base + k + 1], idx[base + k + 2]], axis=1)
        return tri, owner


def _result(fmt, vertices, sizes, indices, problem=None):
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    sizes = np.asarray(sizes, np.int64).ravel()
    indices = np.asarray(indices, np.int64).ravel()
    scan = MeshFileScan(fmt, v, sizes, indices, problem)
    if scan.problem is None:
        scan.problem = _validate(scan)
    return scan


def _failed(fmt, problem):
    return MeshFileScan(fmt, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                        problem)


def _first(idx, n=5):
    return ", ".join(str(int(i)) for i in np.asarray(idx).ravel()[:n])


def _validate(scan):
    v = scan.vertices
    bad_v = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad_v.size:
        return (f"{bad_v.size} of {scan.n_vertices} vertices have NaN or inf coordinates "
                f"(first: {_first(bad_v)})")
    small = np.flatnonzero(scan.face_sizes < 3)
    if small.size:
        return (f"{small.size} of {scan.n_faces} faces have fewer than 3 vertices "
                f"(first: {_first(small)})")
    idx = scan.face_indices
    bad = (idx < 0) | (idx >= scan.n_vertices)
    if bad.any():
        owner = np.repeat(np.arange(scan.n_faces), scan.face_sizes)
        faces = np.unique(owner[bad])
        return (f"{faces.size} of {scan.n_faces} faces index missing vertices (valid "
                f"0..{scan.n_vertices - 1}; first bad faces: {_first(faces)})")
    return None


def scan_mesh_file(path):
    """Parse a mesh file's vertices and faces; never raises on file content.

    Parameters
    ----------
    path : str

    Returns
    -------
    MeshFileScan, or None for a format this module does not read.
    """
    ext = os.path.splitext(path)[1].lower()
    readers = {".off": _scan_off, ".ply": _scan_ply, ".obj": _scan_obj, ".stl": _scan_stl}
    if ext not in readers:
        return None
    fmt = ext[1:]
    try:
        return readers[ext](path)
    except PermissionError as exc:
        return _failed(fmt, f"cannot read the file ({exc.strerror})")
    except OSError as exc:
        return _failed(fmt, f"cannot read the file ({exc.strerror or exc})")
    except (ValueError, IndexError, KeyError, struct.error, UnicodeDecodeError, OverflowError) \
            as exc:
        return _failed(fmt, f"malformed {fmt.upper()} data ({exc})")
    # MemoryError is not caught: running out of memory (a --memory-limit, say) says nothing
    # about the file, and the callers name it as what it is.


def _data_lines(text):
    """Non-empty lines with comments removed, as token lists."""
    out = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if tokens:
            out.append(tokens)
    return out


def _count(token, what, limit):
    n = int(token)
    if n < 0:
        raise ValueError(f"negative {what} count {n}")
    if n > limit:
        raise ValueError(f"{what} count {n} is larger than the file could hold")
    return n


def _scan_off(path):
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        raw = fh.read()
    if b"BINARY" in raw.split(b"\n", 1)[0].upper():
        return _failed("off", "binary OFF is not supported; convert it to ASCII OFF or PLY")
    lines = _data_lines(raw.decode("utf-8", "replace"))
    if not lines or not lines[0][0].endswith("OFF"):
        return _failed("off", "not an OFF file (the first line must be OFF)")
    tokens = lines[0][1:]
    row = 1
    while len(tokens) < 3:
        if row >= len(lines):
            return _failed("off", "truncated OFF header (needs vertex, face and edge counts)")
        tokens += lines[row]
        row += 1
    # Every vertex needs at least 6 bytes ("0 0 0\n"), every face 8 ("3 0 1 2\n").
    nv = _count(tokens[0], "vertex", size // 6 + 1)
    nf = _count(tokens[1], "face", size // 8 + 1)
    vlines = lines[row:row + nv]
    if len(vlines) < nv:
        return _failed("off", f"truncated: {len(vlines)} of {nv} vertices")
    if any(len(t) < 3 for t in vlines):
        bad = next(i for i, t in enumerate(vlines) if len(t) < 3)
        return _failed("off", f"vertex {bad} has fewer than 3 coordinates")
    verts = np.array([t[:3] for t in vlines], np.float64) if nv else np.zeros((0, 3))
    flines = lines[row + nv:row + nv + nf]
    if len(flines) < nf:
        return _failed("off", f"truncated: {len(flines)} of {nf} faces")
    sizes = np.empty(nf, np.int64)
    idx = []
    for i, t in enumerate(flines):
        n = int(t[0])
        if n < 0 or len(t) < n + 1:
            return _failed("off", f"face {i} lists {len(t) - 1} indices but declares {n}")
        sizes[i] = n
        idx.extend(t[1:n + 1])
    return _result("off", verts, sizes, np.array(idx, np.int64) if idx else np.zeros(0, np.int64))


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _scan_ply(path):
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            return _failed("ply", "not a PLY file (the first line must be ply)")
        fmt = None
        elements: list = []  # (name, count, [(prop, dtype) or (prop, (count_dtype, item_dtype))])
        while True:
            line = fh.readline()
            if not line:
                return _failed("ply", "truncated PLY header (no end_header)")
            parts = line.decode("ascii", "replace").split()
            if not parts or parts[0] in ("comment", "obj_info"):
                continue
            if parts[0] == "format":
                fmt = parts[1]
            elif parts[0] == "element":
                elements.append((parts[1], _count(parts[2], parts[1], size), []))
            elif parts[0] == "property":
                if not elements:
                    return _failed("ply", "property before any element in the header")
                if parts[1] == "list":
                    elements[-1][2].append((parts[4], (_PLY_TYPES[parts[2]], _PLY_TYPES[parts[3]])))
                else:
                    elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
            elif parts[0] == "end_header":
                break
        body = fh.read()
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        return _failed("ply", f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        return _failed("ply", "no vertex element")
    if fmt == "ascii":
        data = _ply_ascii(body, elements)
    else:
        data = _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">")
    vert = data["vertex"]
    try:
        verts = np.stack([vert[c] for c in ("x", "y", "z")], axis=1)
    except KeyError:
        return _failed("ply", "vertex element has no x, y, z properties")
    declared = dict(next(e[2] for e in elements if e[0] == "vertex"))
    single = [j for j, c in enumerate("xyz") if declared.get(c) == "f4"]
    if single:
        # An ASCII value past float32's range reads as inf in a float property: pymeshlab
        # drops the vertex and its faces.
        with np.errstate(invalid="ignore"):
            over = np.flatnonzero(np.any(np.abs(verts[:, single]) > np.finfo(np.float32).max,
                                         axis=1))
        if over.size:
            return _failed("ply", f"{over.size} of {len(verts)} vertices have coordinates "
                                  "beyond the range of the declared type float (float32, up to "
                                  f"3.4e38; first: {_first(over)}): declare x, y, z double or "
                                  "scale the mesh")
    if "face" not in data and "tristrips" in data:
        strips = data["tristrips"]
        key = "vertex_indices" if "vertex_indices" in strips else "vertex_index"
        if key not in strips:
            return _failed("ply", "tristrips element has no vertex_indices list")
        tri = _unroll_strips(*strips[key])
        return _result("ply", verts, np.full(len(tri), 3), tri.ravel())
    if "face" not in data:
        return _result("ply", verts, [], [])
    face = data["face"]
    key = "vertex_indices" if "vertex_indices" in face else "vertex_index"
    if key not in face:
        return _failed("ply", "face element has no vertex_indices list")
    sizes, idx = face[key]
    return _result("ply", verts, sizes, idx)


def _unroll_strips(sizes, indices):
    """Triangles of PLY triangle strips, as MeshLab reads them: -1 restarts a strip,
    every other triangle is flipped to keep the orientation, and triangles with a
    repeated corner (the strips' joins) are dropped.

    Returns
    -------
    (n_triangles, 3) int64 array.
    """
    idx = np.asarray(indices, np.int64)
    sizes = np.asarray(sizes, np.int64)
    # A run is a maximal stretch of one strip without -1.
    strip = np.repeat(np.arange(sizes.size), sizes)
    brk = idx < 0
    start = np.ones(idx.size, bool)
    start[1:] = (strip[1:] != strip[:-1]) | brk[:-1]
    run = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    pos = np.arange(idx.size) - first[run]
    # A triangle ends at every position >= 2 of a run whose three corners are valid.
    end = np.flatnonzero(pos >= 2)
    end = end[(run[end - 2] == run[end]) & ~brk[end] & ~brk[end - 1] & ~brk[end - 2]]
    a, b, c = idx[end - 2], idx[end - 1], idx[end]
    odd = (pos[end] - 2) % 2 == 1
    tri = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return tri[keep]


def _ply_ascii(body, elements):
    lines = [line.split() for line in body.decode("ascii", "replace").splitlines() if line.strip()]
    out, row = {}, 0
    for name, count, props in elements:
        rows = lines[row:row + count]
        if len(rows) < count:
            raise ValueError(f"truncated: {len(rows)} of {count} {name} elements")
        row += count
        if row == sum(e[1] for e in elements) and len(lines) > row:
            raise ValueError(f"{len(lines) - row} lines after the last element the header "
                             f"declares (the header's counts are too small: data would be "
                             f"ignored)")
        if name not in ("vertex", "face", "tristrips"):
            continue
        cols: dict = {}
        if all(not isinstance(t, tuple) for _, t in props):
            arr = np.array([r[:len(props)] for r in rows], np.float64).reshape(count, len(props))
            for j, (p, _) in enumerate(props):
                cols[p] = arr[:, j]
        else:
            values: dict = {p: [] for p, _ in props}
            sizes: dict = {p: [] for p, t in props if isinstance(t, tuple)}
            for r in rows:
                pos = 0
                for p, t in props:
                    if isinstance(t, tuple):
                        n = int(r[pos])
                        values[p].extend(r[pos + 1:pos + 1 + n])
                        if len(r) < pos + 1 + n:
                            raise ValueError(f"a {name} list is shorter than its count")
                        sizes[p].append(n)
                        pos += 1 + n
                    else:
                        values[p].append(r[pos])
                        pos += 1
            for p, t in props:
                if isinstance(t, tuple):
                    cols[p] = (np.array(sizes[p], np.int64), np.array(values[p], np.int64))
                else:
                    cols[p] = np.array(values[p], np.float64)
        out[name] = cols
    return out


def _ply_binary(body, elements, order):
    out, pos = {}, 0
    buf = memoryview(body)
    for name, count, props in elements:
        lists = [p for p, t in props if isinstance(t, tuple)]
        if not lists:
            dt = np.dtype([(p, order + t) for p, t in props])
            need = dt.itemsize * count
            if pos + need > len(buf):
                raise ValueError(f"truncated: the {name} block needs {need} bytes")
            arr = np.frombuffer(buf, dt, count, pos)
            pos += need
            if name in ("vertex", "face", "tristrips"):
                out[name] = {p: arr[p].astype(np.float64) for p, _ in props}
            continue
        cols, pos = _ply_binary_lists(buf, pos, count, props, order, name)
        if name in ("vertex", "face", "tristrips"):
            out[name] = cols
    # A line end or a few padding bytes are harmless; a whole record more is data
    # the header does not declare (e.g. faces past the declared count).
    extra = len(buf) - pos
    if extra >= 8:
        raise ValueError(f"{extra} bytes after the last element the header declares "
                         f"(the header's counts are too small: data would be ignored)")
    return out


def _ply_binary_lists(buf, pos, count, props, order, name):
    """An element with list properties: one record layout if every list has the
    first record's length (the usual all-triangle mesh), else record by record."""
    if count == 0:
        return {p: ((np.zeros(0, np.int64), np.zeros(0, np.int64)) if isinstance(t, tuple)
                    else np.zeros(0)) for p, t in props}, pos
    # Lengths of the first record's lists give a candidate fixed layout.
    fields, off = [], pos
    for p, t in props:
        if isinstance(t, tuple):
            cdt = np.dtype(order + t[0])
            n = int(np.frombuffer(buf, cdt, 1, off)[0])
            fields += [(p + "#n", cdt), (p, np.dtype(order + t[1]), (n,))]
            off += cdt.itemsize + n * np.dtype(t[1]).itemsize
        else:
            fields.append((p, np.dtype(order + t)))
            off += np.dtype(t).itemsize
    dt = np.dtype(fields)
    if pos + dt.itemsize * count <= len(buf):
        arr = np.frombuffer(buf, dt, count, pos)
        if all(np.all(arr[p + "#n"] == arr[p].shape[1]) for p, t in props if isinstance(t, tuple)):
            cols: dict = {}
            for p, t in props:
                if isinstance(t, tuple):
                    vals = arr[p].astype(np.int64)
                    cols[p] = (np.full(count, vals.shape[1], np.int64), vals.ravel())
                else:
                    cols[p] = arr[p].astype(np.float64)
            return cols, pos + dt.itemsize * count
    # Variable lengths (polygons): record by record.
    values: dict = {p: [] for p, _ in props}
    sizes: dict = {p: [] for p, t in props if isinstance(t, tuple)}
    for _ in range(count):
        for p, t in props:
            if isinstance(t, tuple):
                cdt, idt = np.dtype(order + t[0]), np.dtype(order + t[1])
                n = int(np.frombuffer(buf, cdt, 1, pos)[0])
                pos += cdt.itemsize
                if n < 0 or pos + n * idt.itemsize > len(buf):
                    raise ValueError(f"truncated {name} list")
                values[p].append(np.frombuffer(buf, idt, n, pos))
                sizes[p].append(n)
                pos += n * idt.itemsize
            else:
                d = np.dtype(order + t)
                values[p].append(np.frombuffer(buf, d, 1, pos)[0])
                pos += d.itemsize
    cols = {}
    for p, t in props:
        if isinstance(t, tuple):
            cols[p] = (np.array(sizes[p], np.int64),
                       np.concatenate(values[p]).astype(np.int64) if values[p] else np.zeros(0, np.int64))
        else:
            cols[p] = np.array(values[p], np.float64)
    return cols, pos


def _scan_obj(path):
    verts: list = []
    sizes: list = []
    idx: list = []
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                t = line.split()
                if len(t) < 4:
                    raise ValueError(f"vertex {len(verts)} has fewer than 3 coordinates")
                verts.append(t[1:4])
            elif line.startswith("f "):
                corners = [int(c.split("/", 1)[0]) for c in line.split()[1:]]
                n_v = len(verts)
                # OBJ indices are 1-based; negative ones count back from the last vertex.
                ids = [c - 1 if c > 0 else (n_v + c if c < 0 else -1) for c in corners]
                sizes.append(len(ids))
                idx.extend(ids)
    v = np.array(verts, np.float64) if verts else np.zeros((0, 3))
    return _result("obj", v, sizes, idx)


def _scan_stl(path):
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(84)
        n = struct.unpack("<I", head[80:84])[0] if len(head) == 84 else -1
        if n >= 0 and size == 84 + 50 * n:
            dt = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tri = np.frombuffer(fh.read(), dt, n)["v"].astype(np.float64)
        else:
            fh.seek(0)
            text = fh.read().decode("ascii", "replace")
            if not text.lstrip().lower().startswith("solid"):
                return _failed("stl", "neither a binary STL (size does not match its "
                                      "triangle count) nor an ASCII STL (no 'solid')")
            rows = [line.split()[1:4] for line in text.splitlines()
                    if line.strip().lower().startswith("vertex")]
            if len(rows) % 3:
                raise ValueError(f"{len(rows)} vertex lines is not a multiple of 3")
            tri = np.array(rows, np.float64).reshape(-1, 3, 3)
    m = tri.shape[0]
    return _result("stl", tri.reshape(-1, 3), np.full(m, 3), np.arange(3 * m))
