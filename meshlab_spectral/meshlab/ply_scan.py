"""The PLY reader of the scan (ASCII and binary, polygon lists and triangle strips; numpy only).
"""

from __future__ import annotations

import os

import numpy as np


from .mesh_scan import _count, _failed, _first, _result

__all__: list[str] = []  # scan_mesh_file (.meshfile) is the way in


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
