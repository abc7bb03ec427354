"""Adversarial cases as a table: input, command (the installed CLI, as a user types it),
expected exit code, and what must be true of the files afterwards.

Each row is a way an earlier version lost, misplaced or overwrote data, wrote
where it should not, crashed or hung, or gave a silently wrong result.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys

import numpy as np
import pymeshlab
import pytest

from meshlab_spectral.testing import synthetic

CLI = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"


def run(args, cwd, env=None, timeout=240):
    return subprocess.run([CLI] + [str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


def digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def save_mesh(path, v, f):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(v, float), np.asarray(f, np.int32)))
    ms.save_current_mesh(str(path))


def chain(path, n_balls=2):
    v, f, _ = synthetic.sphere_chain(n_balls, n_rings=40, n_around=20)
    save_mesh(path, v, f)
    return len(f)


def labels_of(ply):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(ply))
    return ms.current_mesh().face_scalar_array().astype(int)


def write_obj(path, v, faces, one_based=True):
    lines = [f"v {a} {b} {c}" for a, b, c in v]
    lines += ["f " + " ".join(str(i + (1 if one_based else 0)) for i in face) for face in faces]
    path.write_text("\n".join(lines) + "\n")


def write_binary_stl(path, tris):
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(tris)))
        for t in tris:
            fh.write(struct.pack("<3f", 0, 0, 1) + np.asarray(t, "<f4").tobytes() + b"\0\0")


def script(path, body):
    path.write_text("<!DOCTYPE FilterScript>\n<FilterScript>\n" + body + "\n</FilterScript>\n")
    return path


SEGMENT_4 = (' <filter name="Spectral Shape Index Segmentation">\n'
             '  <Param name="Segments" type="RichInt" value="2"/>\n </filter>\n')


# --- the table -----------------------------------------------------------------------------
# Each case: setup(tmp) -> (args, cwd, env or None), expected exit code, check(tmp, result).

def case_relative_out_after_a_bad_mesh(t):
    (t / "in").mkdir()
    (t / "in" / "a_garbage.stl").write_bytes(b"this is not an stl file at all" * 3)
    chain(t / "in" / "b.ply")
    chain(t / "in" / "c.ply")
    return ["batch", "in", "out/x", "-k", "2", "-j", "1", "-q"], t, None


def check_relative_out_after_a_bad_mesh(t, r):
    assert (t / "out" / "x" / "b.ply").exists() and (t / "out" / "x" / "c.ply").exists()
    assert not (t / "in" / "out").exists()


def case_same_stem_inputs(t):
    (t / "in").mkdir()
    n = chain(t / "in" / "a.ply")
    v, f, _ = synthetic.sphere_chain(3, n_rings=40, n_around=20)
    save_mesh(t / "in" / "a.off", v, f)
    write_obj(t / "in" / "a.OBJ", *synthetic.uv_sphere(1.0, 10, 12))
    t.joinpath("n").write_text(str(n))
    return ["batch", "in", "out", "-k", "2", "--format", "both", "-q"], t, None


def check_same_stem_inputs(t, r):
    for stem in ("a_ply", "a_off", "a_OBJ"):
        assert (t / "out" / f"{stem}.ply").exists() and (t / "out" / f"{stem}.seg").exists()
    assert not (t / "out" / "a.ply").exists()
    n = int((t / "n").read_text())
    assert len(np.loadtxt(t / "out" / "a_ply.seg")) == n


def case_out_is_the_input_folder(t):
    (t / "in").mkdir()
    chain(t / "in" / "s.ply")
    t.joinpath("h").write_text(digest(t / "in" / "s.ply"))
    return ["batch", "in", "in", "-k", "2", "-q"], t, None


def check_out_is_the_input_folder(t, r):
    assert "would replace inputs" in r.stderr
    assert digest(t / "in" / "s.ply") == (t / "h").read_text()


def case_out_inside_the_input_folder_twice(t):
    (t / "in").mkdir()
    chain(t / "in" / "s.ply")
    first = run(["batch", "in", "in/out", "-k", "2", "-q"], t)
    assert first.returncode == 0, first.stderr
    return ["batch", "in", "in/out", "-k", "2"], t, None


def check_out_inside_the_input_folder_twice(t, r):
    assert "0 done, 1 up to date" in r.stderr
    assert not (t / "in" / "out" / "out").exists()


def case_concurrent_batch_into_the_same_out(t):
    from meshlab_spectral.runs.manifest import BatchLock

    (t / "in").mkdir()
    chain(t / "in" / "s.ply")
    (t / "out").mkdir()
    # Another live process's write in progress (this test process's pid).
    (t / "out" / f".s.ply.tmp-{os.getpid()}-abc.ply").write_text("in progress")
    lock = BatchLock(str(t / "out"))
    lock.__enter__()
    t.lock = lock
    return ["batch", "in", "out", "-k", "2"], t, None


def check_concurrent_batch_into_the_same_out(t, r):
    t.lock.__exit__(None, None, None)
    assert f"another batch is writing into {t / 'out'} (pid {os.getpid()})" in r.stderr
    assert (t / "out" / f".s.ply.tmp-{os.getpid()}-abc.ply").exists()
    assert not (t / "out" / "s.ply").exists()


def _script_case(t, body, extra=()):
    chain(t / "in.ply")
    (t / "work").mkdir()
    return ["run", script(t / "s.mlx", body), "in.ply", "work/out.ply", *extra], t, None


def case_script_saves_outside_out(t):
    return _script_case(t, SEGMENT_4 + ' <filter name="Save Current Mesh">\n'
                        '  <Param name="FileName" value="../evil.ply"/>\n </filter>')


def check_script_saves_outside_out(t, r):
    assert "outside the output folder" in r.stderr
    assert not (t / "evil.ply").exists() and not (t / "work" / "out.ply").exists()


def case_script_saves_to_an_absolute_path(t):
    return _script_case(t, SEGMENT_4 + ' <filter name="Save Segmentation Labels">\n'
                        f'  <Param name="FileName" value="{t / "abs.seg"}"/>\n </filter>')


def check_script_saves_to_an_absolute_path(t, r):
    assert "outside the output folder" in r.stderr and not (t / "abs.seg").exists()


def case_script_saves_through_a_symlinked_folder(t):
    args = _script_case(t, SEGMENT_4 + ' <filter name="Save Segmentation Labels">\n'
                        '  <Param name="FileName" value="link/x.seg"/>\n </filter>')
    (t / "elsewhere").mkdir()
    os.symlink(t / "elsewhere", t / "work" / "link")
    return args


def check_script_saves_through_a_symlinked_folder(t, r):
    assert "outside the output folder" in r.stderr and not (t / "elsewhere" / "x.seg").exists()


def case_native_filter_writes_outside_out_with_a_string_type(t):
    # pymeshlab's own recording of NXS Build typed output_file RichString; pymeshlab takes the
    # value by the parameter's real type (a file to write), so the rules must too.
    args = _script_case(t, ' <filter name="NXS Build">\n'
                        '  <Param name="input_file" type="RichString" value="../in.ply"/>\n'
                        f'  <Param name="output_file" type="RichString" value="{t / "evil.nxs"}"/>\n'
                        ' </filter>')
    return args


def check_native_filter_writes_outside_out_with_a_string_type(t, r):
    assert "outside the output folder" in r.stderr and "line 5" in r.stderr, r.stderr
    assert not (t / "evil.nxs").exists() and not (t / "work" / "out.ply").exists()


def case_native_filter_reads_a_missing_file(t):
    return _script_case(t, ' <filter name="Set Texture">\n'
                        '  <Param name="textName" type="RichOpenFile" value="nope.png"/>\n'
                        ' </filter>')


def check_native_filter_reads_a_missing_file(t, r):
    assert "does not exist" in r.stderr and "nope.png" in r.stderr, r.stderr


def case_script_native_parameter_in_another_case(t):
    # pymeshlab ignores 'stepsmoothnum' (MeshLab's name is stepSmoothNum) with a warning and
    # smooths 3 steps instead of 0: the run said nothing and wrote the wrong mesh.
    return _script_case(t, ' <filter name="Laplacian Smooth">\n'
                        '  <Param name="stepsmoothnum" type="RichInt" value="0"/>\n </filter>')


def check_script_native_parameter_in_another_case(t, r):
    assert "pymeshlab ignored parameter(s) stepsmoothnum" in r.stderr, r.stderr
    assert not (t / "work" / "out.ply").exists()


def case_script_names_a_filter_by_its_python_name(t):
    return _script_case(t, ' <filter name="meshing_remove_duplicate_vertices"/>\n'
                        ' <filter name="Laplacian Smoth"/>')


def check_script_names_a_filter_by_its_python_name(t, r):
    # The suggestions are names a script may use (pymeshlab's own recording gives them).
    assert "line 3: 'meshing_remove_duplicate_vertices' is pymeshlab's Python name" in r.stderr
    assert "'Remove Duplicate Vertices'" in r.stderr, r.stderr
    assert "line 4: unknown filter 'Laplacian Smoth' (did you mean 'Laplacian Smooth'" in r.stderr
    assert "laplacian_smooth" not in r.stderr


def case_script_problems_at_their_parameters_lines(t):
    return _script_case(t, ' <filter name="Spectral Shape Index Segmentation">\n'
                        '  <Param name="Segmnts" type="RichInt" value="3"/>\n'
                        '  <Param name="Seed" type="RichInt" value="-5"/>\n'
                        '  <Param name="balance" value="-1"/>\n </filter>')


def check_script_problems_at_their_parameters_lines(t, r):
    # An unknown parameter used to hide the value checks of the same filter, Seed=-5 was
    # caught only at run time, and problems were reported at the filter's line.
    for needle in ("line 4: filter 'Spectral Shape Index Segmentation' has no parameter 'Segmnts'",
                   "line 5: filter 'Spectral Shape Index Segmentation': Seed must be between",
                   "line 6: filter 'Spectral Shape Index Segmentation': option balance=-1"):
        assert needle in r.stderr, (needle, r.stderr)


def case_script_saves_over_an_existing_file(t):
    args = _script_case(t, SEGMENT_4 + ' <filter name="Save Segmentation Labels">\n'
                        '  <Param name="FileName" value="keep.seg"/>\n </filter>')
    (t / "work" / "keep.seg").write_text("precious\n")
    return args


def check_script_saves_over_an_existing_file(t, r):
    assert "exists; pass --overwrite" in r.stderr
    assert (t / "work" / "keep.seg").read_text() == "precious\n"


def case_script_pattern_evaluates_expressions(t):
    return _script_case(t, ' <filter name="Spectral Shape Index Segmentation">\n'
                        '  <Param name="Segments" type="RichInt" value="2"/>\n'
                        '  <Param name="SplitLayers" type="RichBool" value="true"/>\n </filter>\n'
                        ' <filter name="Save Segment Layers">\n'
                        '  <Param name="Pattern" value="{stem.__class__.__name__}_{i}.ply"/>\n'
                        ' </filter>')


def check_script_pattern_evaluates_expressions(t, r):
    assert "only {i} and {stem}" in r.stderr and list((t / "work").iterdir()) == []


def case_script_native_parameter_without_type(t):
    return _script_case(t, ' <filter name="Laplacian Smooth">\n'
                        '  <Param name="stepSmoothNum" value="0"/>\n </filter>')


def check_script_native_parameter_without_type(t, r):
    assert "no type attribute" in r.stderr and 'type="RichInt"' in r.stderr


def case_script_bad_values_fail_before_any_write(t):
    return _script_case(t, ' <filter name="Save Current Mesh">\n'
                        '  <Param name="FileName" value="early.ply"/>\n </filter>\n'
                        ' <filter name="Spectral Shape Index Segmentation">\n'
                        '  <Param name="Segments" type="RichInt" value="-3"/>\n'
                        '  <Param name="CurvatureMethod" value="magic"/>\n'
                        '  <Param name="Attribute" value="2bad"/>\n'
                        '  <Param name="balance" value="-1"/>\n </filter>')


def check_script_bad_values_fail_before_any_write(t, r):
    for needle in ("Segments must be >= 0", "unknown curvature method", "muparser identifier",
                   "option balance=-1"):
        assert needle in r.stderr, needle
    assert not (t / "work" / "early.ply").exists()


def case_script_side_output_exists(t):
    args = _script_case(t, SEGMENT_4 + ' <filter name="Save Segmentation Labels">\n'
                        '  <Param name="FileName" value="segments.seg"/>\n </filter>')
    (t / "work" / "segments.seg").write_text("old\n")
    return args


def check_script_side_output_exists(t, r):
    assert (t / "work" / "segments.seg").read_text() == "old\n"
    assert not (t / "work" / "out.ply").exists()


def case_mesh_problem_inside_a_script_is_a_mesh_error(t):
    # The script deletes every face; segmenting nothing is a bad mesh (3), not a bad script (4).
    return _script_case(t, ' <filter name="Select All">\n'
                        '  <Param name="allFaces" type="RichBool" value="true"/>\n'
                        '  <Param name="allVerts" type="RichBool" value="true"/>\n </filter>\n'
                        ' <filter name="Delete Selected Faces"/>\n' + SEGMENT_4)


def check_mesh_problem_inside_a_script_is_a_mesh_error(t, r):
    assert "bad input" in r.stderr and "no faces" in r.stderr


def case_nan_in_obj(t):
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    v = v.astype(object)
    v[3] = ("nan", 0, 0)
    write_obj(t / "m.obj", v, f)
    return ["segment", "m.obj", "o.ply", "-q"], t, None


def check_nan_in_obj(t, r):
    assert "NaN or inf" in r.stderr and not (t / "o.ply").exists()


def case_overflowing_obj_coordinate(t):
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    v = v.astype(object)
    v[0] = ("1e400", 0, 0)
    write_obj(t / "m.obj", v, f)
    return ["segment", "m.obj", "o.ply", "-q"], t, None


check_overflowing_obj_coordinate = check_nan_in_obj


def case_float32_overflow_in_a_ply(t):
    # 1e39 in a 'property float' column: pymeshlab reads inf and drops the vertex; the
    # package said "the file has 4 vertices but pymeshlab loaded 3".
    (t / "m.ply").write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n"
                             "property float y\nproperty float z\nelement face 2\n"
                             "property list uchar int vertex_indices\nend_header\n"
                             "0 0 0\n1e39 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n")
    return ["segment", "m.ply", "o.ply", "-q"], t, None


def check_float32_overflow_in_a_ply(t, r):
    assert "beyond the range of the declared type float" in r.stderr and "first: 1" in r.stderr
    assert not (t / "o.ply").exists()


def case_obj_face_points_at_a_missing_vertex(t):
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    f = np.vstack([f, [[0, 1, len(v) + 5]]])
    write_obj(t / "m.obj", v, f)
    return ["segment", "m.obj", "o.ply", "-q"], t, None


def check_obj_face_points_at_a_missing_vertex(t, r):
    assert "index missing vertices" in r.stderr and not (t / "o.ply").exists()


def case_nan_in_stl(t):
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    tris = v[f]
    tris[5, 1, 2] = np.nan
    write_binary_stl(t / "m.stl", tris)
    return ["segment", "m.stl", "o.ply", "-q"], t, None


check_nan_in_stl = check_nan_in_obj


def case_huge_coordinates(t):
    v, f, _ = synthetic.sphere_chain(2, n_rings=40, n_around=20)
    save_mesh(t / "unit.ply", v, f)
    save_mesh(t / "huge.ply", v * 2.0 ** 1016, f)
    ok = run(["segment", "unit.ply", "unit_out.ply", "-k", "2", "-q"], t)
    assert ok.returncode == 0, ok.stderr
    return ["segment", "huge.ply", "huge_out.ply", "-k", "2", "-q"], t, None


def check_huge_coordinates(t, r):
    assert np.array_equal(labels_of(t / "huge_out.ply"), labels_of(t / "unit_out.ply"))


def case_1100_segments(t):
    save_mesh(t / "s.ply", *synthetic.uv_sphere(1.0, 24, 48))
    return ["segment", "s.ply", "o.ply", "-k", "1100", "--preset", "paper", "-q"], t, None


def check_1100_segments(t, r):
    from meshlab_spectral.meshlab.filter import palette

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(t / "o.ply"))
    m = ms.current_mesh()
    lab = m.face_scalar_array().astype(int)
    assert lab.max() == 1099
    assert np.array_equal(np.round(m.face_color_matrix()[:, :3] * 255).astype(int),
                          palette(1100)[lab].astype(int))


def case_slow_curvature_method_on_a_tiny_mesh(t):
    (t / "tet.off").write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                               "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    return ["segment", "tet.off", "o.ply", "--curvature", "sdqf", "-q"], t, None


def check_slow_curvature_method_on_a_tiny_mesh(t, r):
    assert "fewer than 50 faces" in r.stderr and not (t / "o.ply").exists()


def case_seg_and_mesh_output_are_the_same_file(t):
    chain(t / "m.ply")
    return ["segment", "m.ply", "o.ply", "--seg", "o.ply", "-q"], t, None


def check_seg_and_mesh_output_are_the_same_file(t, r):
    assert "same file" in r.stderr and not (t / "o.ply").exists()


def case_output_is_a_folder(t):
    chain(t / "m.ply")
    (t / "somedir").mkdir()
    return ["segment", "m.ply", "somedir/", "-q"], t, None


def check_output_is_a_folder(t, r):
    assert "is a folder" in r.stderr and list((t / "somedir").iterdir()) == []


def case_unknown_output_format(t):
    chain(t / "m.ply")
    return ["segment", "m.ply", "o.notaformat", "-q"], t, None


def check_unknown_output_format(t, r):
    assert "does not write .notaformat" in r.stderr and not (t / "o.notaformat").exists()


def case_batch_on_a_missing_folder(t):
    return ["batch", "nowhere", "out"], t, None


def check_batch_on_a_missing_folder(t, r):
    assert "no such folder" in r.stderr and not (t / "out").exists()


@pytest.fixture
def _nothing():
    return None


def _limit_case(flag, value):
    def setup(t):
        (t / "in").mkdir()
        chain(t / "in" / "s.ply")
        return ["batch", "in", "out", flag, value], t, None
    return setup


def check_bad_limit(t, r):
    assert "must be a positive number" in r.stderr and not (t / "out").exists()


def case_missing_input_is_a_usage_error(t):
    return ["segment", "nope.ply", "out.ply"], t, None


def check_missing_input_is_a_usage_error(t, r):
    assert "nope.ply: no such file" in r.stderr and not (t / "out.ply").exists()


def case_folder_as_input(t):
    (t / "meshes").mkdir()
    return ["segment", "meshes", "out.ply"], t, None


def check_folder_as_input(t, r):
    assert "is a folder, not a mesh file" in r.stderr and "batch" in r.stderr


def case_header_claims_a_billion_faces(t):
    (t / "m.off").write_text("OFF\n3 1000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    return ["segment", "m.off", "o.ply", "-q"], t, None


def check_header_claims_a_billion_faces(t, r):
    assert "larger than the file could hold" in r.stderr


def case_non_ascii_paths_under_a_c_locale(t):
    (t / "dönèr").mkdir()
    chain(t / "dönèr" / "mésh.ply")
    return ["segment", "dönèr/mésh.ply", "dönèr/öut.ply", "-k", "2", "-q"], t, \
        {"LC_ALL": "C", "LANG": "C"}


def check_non_ascii_paths_under_a_c_locale(t, r):
    assert len(set(labels_of_c(t / "dönèr" / "öut.ply"))) == 2


def labels_of_c(path):
    return labels_of(path)


def case_many_segments_on_a_coarsened_mesh(t):
    save_mesh(t / "s.ply", *synthetic.uv_sphere(1.0, 40, 100))  # 8000 faces: coarsened
    return ["segment", "s.ply", "o.ply", "-k", "2500", "--preset", "paper", "-o", "coarsen=3000",
            "-o", "coarsen_above=5000", "-q"], t, None


def check_many_segments_on_a_coarsened_mesh(t, r):
    assert labels_of(t / "o.ply").max() == 2499


def case_stale_temporary_of_a_killed_run(t):
    chain(t / "m.ply")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (t / f".o.ply.tmp-{dead.pid}-zz.ply").write_text("left by a killed run")
    (t / f".o.ply.tmp-{os.getpid()}-zz.ply").write_text("a live writer's")
    return ["segment", "m.ply", "o.ply", "-k", "2", "-q"], t, None


def check_stale_temporary_of_a_killed_run(t, r):
    left = sorted(p.name for p in t.iterdir() if ".tmp-" in p.name)
    assert left == [f".o.ply.tmp-{os.getpid()}-zz.ply"]


def case_truncated_manifest_line(t):
    (t / "in").mkdir()
    chain(t / "in" / "a.ply")
    chain(t / "in" / "b.ply")
    assert run(["batch", "in", "out", "-k", "2", "-q"], t).returncode == 0
    with open(t / "out" / "manifest.jsonl", "a") as fh:
        fh.write('{"input": "c.ply", "sta')  # a write cut short
    return ["batch", "in", "out", "-k", "2"], t, None


def check_truncated_manifest_line(t, r):
    assert "not JSON" in r.stderr and "0 done, 2 up to date" in r.stderr


def case_manifest_is_a_folder(t):
    (t / "in").mkdir()
    chain(t / "in" / "a.ply")
    (t / "out" / "manifest.jsonl").mkdir(parents=True)
    return ["batch", "in", "out", "-k", "2"], t, None


def check_manifest_is_a_folder(t, r):
    assert "is not a file" in r.stderr and "Traceback" not in r.stderr


def case_output_truncated_by_hand(t):
    (t / "in").mkdir()
    chain(t / "in" / "a.ply")
    chain(t / "in" / "b.ply")
    assert run(["batch", "in", "out", "-k", "2", "--format", "seg", "-q"], t).returncode == 0
    text = (t / "out" / "a.seg").read_text()
    (t / "out" / "a.seg").write_text(text[: len(text) // 2])
    return ["batch", "in", "out", "-k", "2", "--format", "seg"], t, None


def check_output_truncated_by_hand(t, r):
    assert "1 done, 1 up to date" in r.stderr
    assert len((t / "out" / "a.seg").read_text().split()) == len((t / "out" / "b.seg").read_text().split())


def case_quads_get_one_label_per_input_face(t):
    v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    q = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    write_obj(t / "cube.obj", v, q)
    return ["segment", "cube.obj", "o.ply", "-k", "3", "--seg", "o.seg", "--json", "o.json",
            "-q"], t, None


def check_quads_get_one_label_per_input_face(t, r):
    seg = np.loadtxt(t / "o.seg", dtype=int)
    tri = labels_of(t / "o.ply")
    assert seg.shape == (6,) and len(set(seg)) == 3
    assert np.array_equal(tri, np.repeat(seg, 2))  # both triangles of a quad share its label
    # One rule for every count: the input's faces (the --json counted triangles).
    summary = json.loads((t / "o.json").read_text())
    assert (summary["n_faces"], summary["n_triangles"]) == (6, 12)
    assert summary["segment_faces"] == np.bincount(seg).tolist()
    assert summary["segment_triangles"] == np.bincount(tri).tolist()


def case_off_polygons_of_five_and_six_corners(t):
    # OFF polygons of 5+ corners were refused ("triangulate the file first") although PLY and
    # OBJ polygons were triangulated: a pentagonal prism (two pentagons, five quads).
    ang = np.arange(5) * 2 * np.pi / 5
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(5)], axis=1)
    v = np.vstack([ring, ring + [0, 0, 3]])
    faces = [[4, 3, 2, 1, 0], [5, 6, 7, 8, 9]] + [[i, (i + 1) % 5, (i + 1) % 5 + 5, i + 5]
                                                 for i in range(5)]
    (t / "m.off").write_text(f"OFF\n10 {len(faces)} 0\n"
                             + "".join(f"{a} {b} {c}\n" for a, b, c in v)
                             + "".join(f"{len(q)} " + " ".join(map(str, q)) + "\n" for q in faces))
    return ["segment", "m.off", "o.ply", "-k", "2", "--seg", "o.seg", "-q"], t, None


def check_off_polygons_of_five_and_six_corners(t, r):
    seg = np.loadtxt(t / "o.seg", dtype=int)
    assert seg.shape == (7,) and len(set(seg)) == 2, seg


def case_benchmark_id_with_a_path(t):
    (t / "data" / "off").mkdir(parents=True)
    (t / "data" / "nseg_x.tsv").write_text("id\tcategory\tk\n../../escape/1\tX\t2\n")
    return ["benchmark", "--data", "data", "--out", "res", "-q"], t, None


def check_benchmark_id_with_a_path(t, r):
    assert "not a plain name" in r.stderr and not (t / "escape").exists()
    assert "Traceback" not in r.stderr


def case_benchmark_unknown_id(t):
    (t / "data" / "off").mkdir(parents=True)
    (t / "data" / "nseg_x.tsv").write_text("id\tcategory\tk\n1\tX\t2\n")
    return ["benchmark", "--data", "data", "--out", "res", "--ids", "1,999", "-q"], t, None


def check_benchmark_unknown_id(t, r):
    # It ran the known ones and reported NaN scores, exit 0.
    assert "--ids: 999 not in the table" in r.stderr and not (t / "res" / "results.md").exists()


def case_benchmark_archive_that_writes_outside(t):
    import io
    import tarfile

    with tarfile.open(t / "psb.tar", "w") as tf:
        for name in ("psb/nseg_x.tsv", "../escaped.off"):
            data = b"id\tcategory\tk\n"
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
    return ["benchmark", "--data", "psb.tar", "--out", "res", "-q"], t, None


def check_benchmark_archive_that_writes_outside(t, r):
    assert "refusing the archive" in r.stderr and "../escaped.off" in r.stderr, r.stderr
    assert not (t / "res" / "escaped.off").exists() and not (t / "escaped.off").exists()


def case_benchmark_data_that_does_not_exist(t):
    return ["benchmark", "--data", "../shared/psb/psb-dev.tar.xz", "--out", "res", "-q"], t, None


def check_benchmark_data_that_does_not_exist(t, r):
    assert "no such file or folder" in r.stderr and "Princeton" in r.stderr
    assert "Traceback" not in r.stderr


def case_unwritable_output_found_before_computing(t):
    chain(t / "m.ply")
    (t / "ro").mkdir()
    os.chmod(t / "ro", 0o555)
    return ["segment", "m.ply", "ro/o.ply", "-q"], t, None


def check_unwritable_output_found_before_computing(t, r):
    os.chmod(t / "ro", 0o755)
    assert "not writable" in r.stderr


CASES = [
    # (name, setup, expected exit code, check)
    ("relative OUT after a bad mesh", case_relative_out_after_a_bad_mesh, 1,
     check_relative_out_after_a_bad_mesh),
    ("same-stem inputs", case_same_stem_inputs, 0, check_same_stem_inputs),
    ("OUT = input folder", case_out_is_the_input_folder, 2, check_out_is_the_input_folder),
    ("OUT inside the input folder, twice", case_out_inside_the_input_folder_twice, 0,
     check_out_inside_the_input_folder_twice),
    ("two concurrent batches", case_concurrent_batch_into_the_same_out, 2,
     check_concurrent_batch_into_the_same_out),
    ("script saves outside OUT", case_script_saves_outside_out, 4, check_script_saves_outside_out),
    ("script saves to an absolute path", case_script_saves_to_an_absolute_path, 4,
     check_script_saves_to_an_absolute_path),
    ("script saves through a symlinked folder", case_script_saves_through_a_symlinked_folder, 4,
     check_script_saves_through_a_symlinked_folder),
    ("script saves over an existing file", case_script_saves_over_an_existing_file, 4,
     check_script_saves_over_an_existing_file),
    ("script Pattern with an expression", case_script_pattern_evaluates_expressions, 4,
     check_script_pattern_evaluates_expressions),
    ("native parameter without a type", case_script_native_parameter_without_type, 4,
     check_script_native_parameter_without_type),
    ("bad script values fail before any write", case_script_bad_values_fail_before_any_write, 4,
     check_script_bad_values_fail_before_any_write),
    ("native file parameter typed RichString", case_native_filter_writes_outside_out_with_a_string_type,
     4, check_native_filter_writes_outside_out_with_a_string_type),
    ("native RichOpenFile that does not exist", case_native_filter_reads_a_missing_file, 4,
     check_native_filter_reads_a_missing_file),
    ("native parameter name in another case", case_script_native_parameter_in_another_case, 4,
     check_script_native_parameter_in_another_case),
    ("filter named by its Python name", case_script_names_a_filter_by_its_python_name, 4,
     check_script_names_a_filter_by_its_python_name),
    ("script problems at their parameters' lines", case_script_problems_at_their_parameters_lines,
     4, check_script_problems_at_their_parameters_lines),
    ("script side output exists", case_script_side_output_exists, 4, check_script_side_output_exists),
    ("mesh problem inside a script", case_mesh_problem_inside_a_script_is_a_mesh_error, 3,
     check_mesh_problem_inside_a_script_is_a_mesh_error),
    ("NaN in OBJ", case_nan_in_obj, 3, check_nan_in_obj),
    ("overflowing OBJ coordinate", case_overflowing_obj_coordinate, 3,
     check_overflowing_obj_coordinate),
    ("OBJ face at a missing vertex", case_obj_face_points_at_a_missing_vertex, 3,
     check_obj_face_points_at_a_missing_vertex),
    ("float32 overflow in a PLY", case_float32_overflow_in_a_ply, 3,
     check_float32_overflow_in_a_ply),
    ("NaN in STL", case_nan_in_stl, 3, check_nan_in_stl),
    ("1e306 coordinates", case_huge_coordinates, 0, check_huge_coordinates),
    ("1100 segments", case_1100_segments, 0, check_1100_segments),
    ("slow curvature method on a tiny mesh", case_slow_curvature_method_on_a_tiny_mesh, 3,
     check_slow_curvature_method_on_a_tiny_mesh),
    ("--seg is OUT", case_seg_and_mesh_output_are_the_same_file, 2,
     check_seg_and_mesh_output_are_the_same_file),
    ("OUT is a folder", case_output_is_a_folder, 2, check_output_is_a_folder),
    ("unknown output format", case_unknown_output_format, 2, check_unknown_output_format),
    ("batch on a missing folder", case_batch_on_a_missing_folder, 2, check_batch_on_a_missing_folder),
    ("--timeout -1", _limit_case("--timeout", "-1"), 2, check_bad_limit),
    ("--timeout 0 (used to mean no limit)", _limit_case("--timeout", "0"), 2, check_bad_limit),
    ("--memory-limit 0 (used to mean no limit)", _limit_case("--memory-limit", "0"), 2,
     check_bad_limit),
    ("--timeout nan", _limit_case("--timeout", "nan"), 2, check_bad_limit),
    ("--memory-limit -1", _limit_case("--memory-limit", "-1"), 2, check_bad_limit),
    ("missing input (README: exit 2)", case_missing_input_is_a_usage_error, 2,
     check_missing_input_is_a_usage_error),
    ("a folder as input", case_folder_as_input, 2, check_folder_as_input),
    ("header claims 1e9 faces", case_header_claims_a_billion_faces, 3,
     check_header_claims_a_billion_faces),
    ("non-ASCII paths, C locale", case_non_ascii_paths_under_a_c_locale, 0,
     check_non_ascii_paths_under_a_c_locale),
    ("many segments on a coarsened mesh", case_many_segments_on_a_coarsened_mesh, 0,
     check_many_segments_on_a_coarsened_mesh),
    ("stale temporary of a killed run", case_stale_temporary_of_a_killed_run, 0,
     check_stale_temporary_of_a_killed_run),
    ("truncated manifest line", case_truncated_manifest_line, 0, check_truncated_manifest_line),
    ("manifest is a folder", case_manifest_is_a_folder, 2, check_manifest_is_a_folder),
    ("output truncated by hand", case_output_truncated_by_hand, 0, check_output_truncated_by_hand),
    ("quads: one label per input face", case_quads_get_one_label_per_input_face, 0,
     check_quads_get_one_label_per_input_face),
    ("OFF polygons of 5 corners", case_off_polygons_of_five_and_six_corners, 0,
     check_off_polygons_of_five_and_six_corners),
    ("benchmark id with a path", case_benchmark_id_with_a_path, 2, check_benchmark_id_with_a_path),
    ("benchmark --ids unknown", case_benchmark_unknown_id, 2, check_benchmark_unknown_id),
    ("benchmark archive member outside", case_benchmark_archive_that_writes_outside, 2,
     check_benchmark_archive_that_writes_outside),
    ("benchmark --data missing", case_benchmark_data_that_does_not_exist, 2,
     check_benchmark_data_that_does_not_exist),
]
if os.geteuid() != 0:  # root writes anywhere
    CASES.append(("unwritable output", case_unwritable_output_found_before_computing, 2,
                  check_unwritable_output_found_before_computing))


class _Tmp(type(__import__("pathlib").Path())):
    """A tmp path that can carry a test's state (e.g. a held lock)."""


@pytest.mark.parametrize("name, setup, code, check", CASES, ids=[c[0] for c in CASES])
def test_adversarial(tmp_path, name, setup, code, check):
    t = _Tmp(tmp_path)
    args, cwd, env = setup(t)
    r = run(args, cwd, env)
    assert r.returncode == code, f"{name}: exit {r.returncode}\n{r.stderr}"
    assert "Traceback" not in r.stderr, r.stderr
    check(t, r)
