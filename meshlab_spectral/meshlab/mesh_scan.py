"""What a scan of a mesh file found, and the OFF, OBJ and STL readers (numpy only).

:class:`MeshFileScan` is the result of every reader; the checks every format
shares (indices in range, finite coordinates) are here too.
"""

from __future__ import annotations

import os
import struct
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["MeshFileScan"]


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
    text = raw.decode("utf-8", "replace")
    if "#" not in text:
        scan = _scan_plain_off(text, size)
        if scan is not None:
            return scan
    lines = _data_lines(text)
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


def _numbers(lines, dtype):
    """The whitespace-separated numbers of ``lines`` parsed in C, or None where one is not."""
    with warnings.catch_warnings():
        # numpy warns (and stops) at the first token it cannot parse; the caller sees the count.
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return np.fromstring(" ".join(lines), dtype=dtype, sep=" ")
        except ValueError:
            return None


def _scan_plain_off(text, size):
    """The common OFF file (no comments, the same number of values on every vertex line, no
    extra values after a face's indices) parsed in C; None for anything else, which
    :func:`_scan_off`'s line-by-line reader then reads (and words the errors of).

    Gives the same arrays as the line-by-line reader: a test compares the two.
    """
    lines = text.splitlines()
    counts = np.fromiter(map(len, map(str.split, lines)), np.int64, len(lines))
    if not counts.all():  # blank lines: keep the others
        lines = [line for line, c in zip(lines, counts) if c]
        counts = counts[counts > 0]
    if not lines:
        return None
    head = lines[0].split()
    if head[0] != "OFF" or len(head) not in (1, 4):
        return None
    row = 1 if len(head) == 4 else 2
    tokens = head[1:] if len(head) == 4 else (lines[1].split() if len(lines) > 1 else [])
    if len(tokens) < 3:
        return None
    try:
        nv = _count(tokens[0], "vertex", size // 6 + 1)
        nf = _count(tokens[1], "face", size // 8 + 1)
    except ValueError:
        return None
    vcounts, fcounts = counts[row:row + nv], counts[row + nv:row + nv + nf]
    if nv == 0 or nf == 0 or vcounts.size < nv or fcounts.size < nf:
        return None
    per_vertex = int(vcounts[0])
    if per_vertex < 3 or np.any(vcounts != per_vertex):
        return None
    coords = _numbers(lines[row:row + nv], np.float64)
    if coords is None or coords.size != nv * per_vertex:
        return None
    ints = _numbers(lines[row + nv:row + nv + nf], np.int64)
    if ints is None or ints.size != int(fcounts.sum()):
        return None
    starts = np.concatenate([[0], np.cumsum(fcounts)[:-1]])
    sizes = ints[starts]
    if np.any(fcounts != sizes + 1):
        return None
    keep = np.ones(ints.size, bool)
    keep[starts] = False
    return _result("off", coords.reshape(nv, per_vertex)[:, :3], sizes, ints[keep])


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
