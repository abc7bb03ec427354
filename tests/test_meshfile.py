"""Mesh files are read and checked before pymeshlab sees them.

pymeshlab's loader writes past its vertex array on a face that indexes a
missing vertex (valgrind: an invalid write in UpdateNormal::PerVertexAngleWeighted
inside meshlab::loadMesh); that heap damage crashed the test suite later, in
an unrelated test. So bad files must be refused without calling it at all.
"""

import os
import struct

import numpy as np
import pymeshlab
import pytest

import meshlab_spectral
from meshlab_spectral import MeshError
from meshlab_spectral.testing import synthetic
from meshlab_spectral.meshlab.io import load_mesh_file
from meshlab_spectral.meshlab.meshfile import scan_mesh_file


@pytest.fixture
def no_pymeshlab_load(monkeypatch):
    """Make any pymeshlab file load fail loudly."""
    def refuse(self, *a, **k):
        raise AssertionError("pymeshlab was asked to load a file the package should have refused")
    monkeypatch.setattr(pymeshlab.MeshSet, "load_new_mesh", refuse)


def _binary_ply(path, v, f):
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(head.encode())
        fh.write(np.asarray(v, "<f4").tobytes())
        for tri in f:
            fh.write(struct.pack("<B3i", 3, *tri))


BAD_INDEX_FILES = {
    "bad.off": "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 7\n",
    "bad.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n",
    "bad_ascii.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      "property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
                      "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 5\n"),
}


@pytest.mark.parametrize("name", sorted(BAD_INDEX_FILES) + ["bad_binary.ply"])
def test_faces_indexing_missing_vertices_never_reach_pymeshlab(tmp_path, no_pymeshlab_load, name):
    path = tmp_path / name
    if name == "bad_binary.ply":
        _binary_ply(path, [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 1, 3]])
    else:
        path.write_text(BAD_INDEX_FILES[name])
    with pytest.raises(MeshError, match=r"1 of 2 faces index missing vertices.*first bad faces: 1"):
        meshlab_spectral.load_meshset(str(path))


@pytest.mark.parametrize("text, message", [
    ("OFF\n3 1 0\n0 0 nan\n1 0 0\n0 1 0\n3 0 1 2\n", "NaN or inf"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n", "truncated: 2 of 3 vertices"),
    ("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "truncated: 1 of 2 faces"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n", "fewer than 3 vertices"),
    ("OFF\n3 1000000000 0\n0 0 0\n", "larger than the file could hold"),
    ("not a mesh\n", "not an OFF file"),
])
def test_malformed_off_is_described(tmp_path, no_pymeshlab_load, text, message):
    path = tmp_path / "m.off"
    path.write_text(text)
    with pytest.raises(MeshError, match=message) as e:
        load_mesh_file(str(path))
    assert str(path) in str(e.value)


def test_scan_agrees_with_pymeshlab_on_clean_files(tmp_path, sample_path):
    # Oracle: pymeshlab's own reading of files pymeshlab wrote, in every format.
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample_path)
    ref_v, ref_f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    for name, opts in (("a.off", {}), ("b.ply", {"binary": True}), ("c.ply", {"binary": False}),
                       ("d.obj", {})):
        path = str(tmp_path / name)
        ms.save_current_mesh(path, **opts)
        scan = scan_mesh_file(path)
        assert scan.problem is None, name
        assert scan.is_triangle_mesh and scan.n_faces == len(ref_f)
        assert np.array_equal(scan.face_indices.reshape(-1, 3), ref_f), name
        assert np.allclose(scan.vertices, ref_v, rtol=1e-6, atol=1e-6), name


def test_polygons_get_one_label_map_per_input_face(tmp_path):
    # A cube of 6 quads: pymeshlab makes 12 triangles, two per input face.
    v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    q = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]
    path = tmp_path / "cube.obj"
    path.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                    + "".join("f " + " ".join(map(str, f)) + "\n" for f in q))
    lm = load_mesh_file(str(path))
    assert lm.n_input_faces == 6 and lm.meshset.current_mesh().face_number() == 12
    assert lm.face_of_triangle.tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    assert "polygons" in lm.notes[0]


def test_stl_keeps_every_facet_in_file_order(tmp_path):
    # A zero-area facet in the middle: one triangle per facet, welded corners.
    tris = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
                     [[1, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    path = tmp_path / "t.stl"
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", 3))
        for t in tris:
            fh.write(struct.pack("<3f", 0, 0, 1) + t.astype("<f4").tobytes() + b"\0\0")
    ms = load_mesh_file(str(path)).meshset  # a Mesh must not outlive its MeshSet
    m = ms.current_mesh()
    assert m.face_number() == 3 and m.vertex_number() == 5
    assert np.allclose(m.vertex_matrix()[m.face_matrix()], tris)


def test_a_failed_load_leaves_the_working_directory_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    # A format the numpy scanner leaves to pymeshlab, whose failed COLLADA load moves
    # the working directory to the file's folder (measured: pymeshlab-facts).
    bad = tmp_path / "sub" / "garbage.dae"
    bad.write_bytes(b"garbage")
    with pytest.raises(MeshError, match="pymeshlab cannot read it"):
        load_mesh_file(str(bad))
    assert os.getcwd() == str(tmp_path)


def _write_tristrips_ply(path, vertices, strips, binary):
    """A PLY whose triangles are an ``element tristrips`` (as in the igea scan),
    written with plyfile (a second, independent writer)."""
    plyfile = pytest.importorskip("plyfile")
    vert = np.array([tuple(p) for p in vertices], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    ts = np.empty(len(strips), dtype=[("vertex_indices", "O")])
    ts["vertex_indices"] = [np.asarray(s, np.int32) for s in strips]
    elements = [plyfile.PlyElement.describe(vert, "vertex"),
                plyfile.PlyElement.describe(ts, "tristrips", len_types={"vertex_indices": "i4"},
                                            val_types={"vertex_indices": "i4"})]
    plyfile.PlyData(elements, text=not binary).write(str(path))


@pytest.mark.parametrize("binary", [False, True])
def test_triangle_strips_are_read_as_pymeshlab_reads_them(tmp_path, binary):
    # A 6x5 grid as two strips per row pair with a -1 restart and a degenerate
    # join; pymeshlab's own reader is the oracle for the unrolled triangles.
    nx, ny = 6, 5
    v = np.array([[x, y, 0.1 * x * y] for y in range(ny) for x in range(nx)], float)
    strips = []
    for y in range(0, ny - 1, 2):
        s = []
        for x in range(nx):
            s += [y * nx + x, (y + 1) * nx + x]
        if y + 2 < ny:
            s += [-1] + sum(([(y + 1) * nx + x, (y + 2) * nx + x] for x in range(nx)), [])
        strips.append(s)
    strips.append([0, 0, 1, nx])  # a degenerate first triangle, then a real one
    path = tmp_path / "strips.ply"
    _write_tristrips_ply(path, v, strips, binary)
    scan = scan_mesh_file(str(path))
    assert scan.problem is None
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    want = ms.current_mesh().face_matrix()
    assert len(want) == 2 * (nx - 1) * (ny - 1) + 1
    assert np.array_equal(scan.triangles()[0], want)
    # And the package loads it as a mesh, not as a point cloud.
    loaded = load_mesh_file(str(path))
    assert loaded.meshset.current_mesh().face_number() == len(want)


@pytest.mark.parametrize("binary", [True, False])
def test_faces_past_the_declared_count_are_refused_not_ignored(tmp_path, binary):
    # A PLY whose header declares 4 faces fewer than the file holds: pymeshlab
    # would read the declared ones and drop the rest without a word.
    v, f = synthetic.uv_sphere(1.0, 8, 12)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
    good = tmp_path / "good.ply"
    ms.save_current_mesh(str(good), binary=binary, save_face_color=False,
                         save_vertex_color=False, save_vertex_normal=False)
    assert scan_mesh_file(str(good)).problem is None
    raw = good.read_bytes()
    n = len(f)
    bad = tmp_path / "bad.ply"
    bad.write_bytes(raw.replace(b"element face %d" % n, b"element face %d" % (n - 4), 1))
    problem = scan_mesh_file(str(bad)).problem
    assert problem is not None and "after the last element" in problem
    with pytest.raises(MeshError, match="after the last element"):
        load_mesh_file(str(bad))


def test_running_out_of_memory_is_not_blamed_on_the_file(tmp_path, monkeypatch, capsys):
    # A MemoryError while reading (a --memory-limit) was reported as "malformed PLY data".
    from meshlab_spectral.cli import main
    from meshlab_spectral.meshlab import meshfile, ply_scan

    path = tmp_path / "m.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                    "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")

    def exhausted(*args):
        raise MemoryError

    monkeypatch.setattr(ply_scan, "_ply_ascii", exhausted)
    with pytest.raises(MemoryError):
        meshfile.scan_mesh_file(str(path))
    assert main(["segment", str(path), str(tmp_path / "o.ply")]) == 1
    err = capsys.readouterr().err
    assert "out of memory" in err and "malformed" not in err and "internal error" not in err


PLAIN_OFF_CASES = {
    "triangles": "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1.25e-3\n3 0 1 2\n3 0 2 3\n",
    "counts on the first line, blank lines": "OFF 4 2 0\n\n0 0 0\n1 0 0\n\n0 1 0\n0 0 1\n3 0 1 2\n\n3 0 2 3\n",
    "vertex colours": "OFF\n4 1 0\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n0 0 1 1 1 1\n4 0 1 2 3\n",
    "a quad and a triangle": "OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 2\n4 0 1 2 3\n3 0 2 4\n",
    "CRLF": "OFF\r\n3 1 0\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n3 0 1 2\r\n",
}


@pytest.mark.parametrize("name", sorted(PLAIN_OFF_CASES))
def test_the_fast_off_reader_gives_what_the_line_reader_gives(tmp_path, monkeypatch, name):
    from meshlab_spectral.meshlab import mesh_scan

    path = tmp_path / "m.off"
    path.write_bytes(PLAIN_OFF_CASES[name].encode())
    fast = mesh_scan._scan_plain_off(path.read_text(), path.stat().st_size)
    assert fast is not None, "the C path should take this file"
    monkeypatch.setattr(mesh_scan, "_scan_plain_off", lambda text, size: None)
    lines = mesh_scan._scan_off(str(path))
    assert fast.problem is None and lines.problem is None
    for field in ("vertices", "face_sizes", "face_indices"):
        a, b = getattr(fast, field), getattr(lines, field)
        assert a.dtype == b.dtype and np.array_equal(a, b), field


@pytest.mark.parametrize("text, message", [
    # As one stream of numbers these would read as two triangles: only the lines tell.
    ("OFF\n5 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 1 1\n3 0 1\n2 3 4 0 1\n", "face 0 lists 2 indices"),
    ("OFF\n3 1 0\n0 0 0\n1 0 x\n0 1 0\n3 0 1 2\n", "could not convert|invalid|x"),
    ("OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", "vertex 1 has fewer than 3 coordinates"),
])
def test_what_the_fast_reader_cannot_take_is_read_by_lines(tmp_path, no_pymeshlab_load, text,
                                                           message):
    from meshlab_spectral.meshlab import mesh_scan

    path = tmp_path / "m.off"
    path.write_text(text)
    assert mesh_scan._scan_plain_off(text, len(text)) is None
    with pytest.raises(MeshError, match=message):
        load_mesh_file(str(path))
