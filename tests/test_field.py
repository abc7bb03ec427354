"""What a new user types: the installed command, scripts recorded by pymeshlab itself,
the help text, quiet mode, OBJ outputs, curvature names.

Each test is a promise a field test found broken once.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pymeshlab
import pytest

from meshlab_spectral.testing import synthetic

CLI = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"


def run(args, cwd, timeout=240):
    return subprocess.run([CLI] + [str(a) for a in args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture
def chain_ply(tmp_path):
    v, f, _ = synthetic.sphere_chain(2, n_rings=20, n_around=12)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    path = tmp_path / "chain.ply"
    ms.save_current_mesh(str(path))
    return path


def _record_chain(ms):
    """Filters from several pymeshlab categories (smoothing with a parameter named
    after a Python keyword, cleaning, selection, orientation, quality, colour,
    transform, remeshing, normals), applied in process so the script is recorded."""
    ms.apply_coord_taubin_smoothing(lambda_=0.5, mu=-0.53, stepsmoothnum=3)
    ms.meshing_remove_duplicate_vertices()
    ms.compute_selection_by_condition_per_face(condselect="fi < 10")
    ms.set_selection_none()
    ms.meshing_invert_face_orientation(forceflip=True)
    ms.meshing_re_orient_faces_coherently()
    ms.compute_scalar_by_discrete_curvature_per_vertex(curvaturetype="Mean Curvature")
    ms.compute_color_from_scalar_per_vertex()
    ms.compute_matrix_from_scaling_or_normalization(axisx=2.0, uniformflag=True)
    ms.meshing_surface_subdivision_loop(iterations=1)
    ms.apply_normal_smoothing_per_face()


def test_a_script_recorded_by_pymeshlab_replays_with_the_segmentation(tmp_path, chain_ply):
    from meshlab_spectral.meshlab import mlx

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(chain_ply))
    _record_chain(ms)
    recorded = tmp_path / "recorded.mlx"
    ms.save_filter_script(str(recorded))
    text = recorded.read_text()
    assert 'name="lambda"' in text and "Taubin Smooth" in text  # as MeshLab writes it
    # The oracle: the same filters applied by pymeshlab in this process.
    expected = ms.current_mesh()
    script = tmp_path / "chain.mlx"
    mlx.compose(script, recorded, mlx.segment_filter_xml(3))
    res = run(["run", script, chain_ply, "out.ply", "-q"], tmp_path)
    assert res.returncode == 0, res.stderr
    out = pymeshlab.MeshSet()
    out.load_new_mesh(str(tmp_path / "out.ply"))
    got = out.current_mesh()
    assert got.face_number() == expected.face_number() == 4 * 480  # Loop subdivision ran
    np.testing.assert_allclose(got.vertex_matrix(), expected.vertex_matrix(), atol=1e-5)
    np.testing.assert_array_equal(got.face_matrix(), expected.face_matrix())
    # Vertex colours from "Colorize by vertex Quality" survive the segmentation,
    # which writes face colours and the segment id as face quality.
    np.testing.assert_allclose(got.vertex_color_matrix(), expected.vertex_color_matrix(), atol=1e-2)
    assert sorted(set(got.face_scalar_array().astype(int))) == [0, 1, 2]


def test_obj_output_names_its_material_after_itself_and_leaves_no_hidden_file(tmp_path, chain_ply):
    res = run(["segment", chain_ply, "out.obj", "-k", "2", "-q"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.ply", "out.obj", "out.obj.mtl"]
    mtllib = [line for line in (tmp_path / "out.obj").read_text().splitlines()
              if line.startswith("mtllib")]
    assert mtllib == ["mtllib ./out.obj.mtl"]
    # pymeshlab reads the colours back through that material file.
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(tmp_path / "out.obj"))
    colours = {tuple(np.round(c, 3)) for c in ms.current_mesh().face_color_matrix()}
    assert len(colours) == 2


def test_quiet_prints_nothing_on_either_stream(tmp_path, chain_ply):
    # pymeshlab's plugin loader writes "Reading filter with name ..." lines on
    # both file descriptors when a script is loaded; -q silences all of it.
    from meshlab_spectral.meshlab import mlx

    script = tmp_path / "s.mlx"
    mlx.compose(script, mlx.segment_filter_xml(2))
    (tmp_path / "in").mkdir()
    shutil.copy(chain_ply, tmp_path / "in" / "chain.ply")
    for args in (["segment", chain_ply, "a.ply", "-k", "2", "-q"],
                 ["run", script, chain_ply, "b.ply", "-q"],
                 ["batch", "in", "out", "-k", "2", "-q"]):
        res = run(args, tmp_path)
        assert res.returncode == 0, (args, res.stderr)
        assert res.stdout == "" and res.stderr == "", (args, res.stdout, res.stderr)
    # info's report is its result: -q leaves it, and only it, on stdout.
    res = run(["info", chain_ply, "-q"], tmp_path)
    assert res.stderr == "" and "n_faces: 480" in res.stdout and "Reading" not in res.stdout
    loud = run(["segment", chain_ply, "c.ply", "-k", "2"], tmp_path)
    assert "2 segments" in loud.stderr  # the check above can fail: without -q it prints


@pytest.mark.parametrize("given, canonical", [
    ("TAUBIN", "Taubin approximation"), ("taubin approximation", "Taubin approximation"),
    ("pca", "Principal Component Analysis"), ("Discrete", "Discrete"),
    ("sdqf", "Scale Dependent Quadric Fitting"), ("quadric", "Quadric Fitting"),
    ("cycles", "Normal Cycles"),
])
def test_curvature_short_names_in_any_case(given, canonical):
    from meshlab_spectral.meshlab.curvature import CURVATURE_METHODS, resolve_curvature_method

    assert canonical in CURVATURE_METHODS
    assert resolve_curvature_method(given) == canonical


def test_the_curvature_method_given_on_the_command_line_is_the_one_used(tmp_path, chain_ply):
    res = run(["segment", chain_ply, "o.ply", "-k", "2", "--curvature", "TAUBIN",
               "--json", "o.json", "-q"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "o.json").read_text())["curvature_method"] == "Taubin approximation"
    bad = run(["segment", chain_ply, "p.ply", "--curvature", "nonsense"], tmp_path)
    assert bad.returncode == 2 and "quadric" in bad.stderr and not (tmp_path / "p.ply").exists()


def _subparsers():
    from meshlab_spectral.cli import _build_parser

    parser, _ = _build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, sub.choices


def test_every_option_and_argument_has_help_and_shows_its_default():
    parser, commands = _subparsers()
    assert {"segment", "run", "info", "render", "batch", "benchmark", "view"} <= set(commands)
    missing = []
    for name, p in commands.items():
        # ArgumentDefaultsHelpFormatter appends "(default: ...)" to every option's help.
        if not issubclass(p.formatter_class, argparse.ArgumentDefaultsHelpFormatter):
            missing.append(f"{name}: defaults not shown")
        text = p.format_help()
        for a in p._actions:
            if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
                continue
            if not a.help:
                missing.append(f"{name} {a.dest}: no help")
            elif a.option_strings and not any(a.default is x for x in (None, False, argparse.SUPPRESS)) \
                    and a.default != [] and "default" not in a.help.lower() \
                    and f"(default: {a.default})" not in " ".join(text.split()):
                missing.append(f"{name} {a.dest}: default {a.default!r} not in --help")
    assert not missing, missing


def test_help_text_as_printed_names_the_defaults(tmp_path):
    res = run(["segment", "--help"], tmp_path)
    assert res.returncode == 0
    assert "(default: default)" in res.stdout and "Discrete" in res.stdout


def test_version_names_the_package_and_its_dependencies(tmp_path):
    import meshlab_spectral

    res = run(["--version"], tmp_path)
    assert res.returncode == 0
    words = res.stdout.split()
    assert "meshlab-spectral" in res.stdout and meshlab_spectral.__version__ in words
    for dep in ("pymeshlab", "numpy", "scipy"):
        assert dep in res.stdout


def test_a_misspelt_native_filter_is_refused_even_when_close_to_a_real_one(tmp_path, chain_ply):
    # "Remove Duplicate Vertice" is one letter from a real filter: the validator
    # asks pymeshlab's own script runner, which does not know it, so nothing runs.
    bad = tmp_path / "bad.mlx"
    bad.write_text('<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name="Remove Duplicate Vertice"/>\n'
                   ' <filter name="Save Current Mesh">\n'
                   '  <Param name="FileName" type="RichSaveFile" value="side.ply"/>\n </filter>\n'
                   '</FilterScript>\n')
    res = run(["run", bad, chain_ply, "out.ply"], tmp_path)
    assert res.returncode == 4
    assert "line 3: unknown filter 'Remove Duplicate Vertice'" in res.stderr
    assert not (tmp_path / "out.ply").exists() and not (tmp_path / "side.ply").exists()


@pytest.mark.parametrize("args,message", [
    (["--threads", "100000"], "at most the number of cores"),
    (["--seed", "-1"], "between 0 and 2**32 - 1"),
    (["--seed", str(2 ** 40)], "between 0 and 2**32 - 1"),
])
def test_threads_and_seed_out_of_range_are_usage_errors_before_any_work(tmp_path, chain_ply,
                                                                       args, message):
    res = run(["segment", chain_ply, "o.ply", *args], tmp_path)
    assert res.returncode == 2 and message in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o.ply").exists()


def test_a_point_cloud_output_is_refused_and_a_label_losing_one_warned(tmp_path, chain_ply):
    res = run(["segment", chain_ply, "o.xyz", "-k", "2"], tmp_path)
    assert res.returncode == 2 and "points only" in res.stderr, res.stderr
    assert not (tmp_path / "o.xyz").exists()
    res = run(["segment", chain_ply, "o.wrl", "-k", "2"], tmp_path)
    assert res.returncode == 0 and "not even colours" in res.stderr, res.stderr
    res = run(["segment", chain_ply, "o.stl", "-k", "2"], tmp_path)
    assert res.returncode == 0 and "as face colours only" in res.stderr, res.stderr
    res = run(["segment", chain_ply, "p.stl", "-k", "2", "--seg", "p.seg"], tmp_path)
    assert res.returncode == 0 and "warning" not in res.stderr, res.stderr
    res = run(["segment", chain_ply, "o.ply", "-k", "2"], tmp_path)
    assert res.returncode == 0 and "warning" not in res.stderr, res.stderr


def test_mistyped_options_and_option_names_get_a_did_you_mean(sample_path, capsys):
    from meshlab_spectral.cli import main

    for argv, hint in ((["segment", sample_path, "o.ply", "--segmnts", "3"], "--segments"),
                       (["batch", "a", "b", "--jobz", "2"], "--jobs"),
                       (["segment", sample_path, "o.ply", "-o", "balanc=1"], "balance")):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage error
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2 and f"did you mean {hint}" in err, (argv, err)


def _tiny_file_system(path, size="64k", read_only=False):
    """Mount a tmpfs of ``size`` at ``path`` (root only); False where that is not allowed."""
    path.mkdir()
    opts = f"size={size}" + (",ro" if read_only else "")
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)],
                           capture_output=True)
    except FileNotFoundError:
        return False
    return r.returncode == 0


def test_a_full_disk_is_named_as_such_and_nothing_is_left_behind(tmp_path, sample_path):
    # pymeshlab reports only "Output Stream Error"; the CLI called it bad input (exit 3).
    full = tmp_path / "full"
    if os.geteuid() != 0 or not _tiny_file_system(full):
        pytest.skip("needs root to mount a 64 kB tmpfs")
    try:
        r = run(["segment", sample_path, str(full / "o.ply"), "-q"], tmp_path)
        assert r.returncode == 1 and "No space left on device" in r.stderr, r.stderr
        assert "bad input" not in r.stderr and list(full.iterdir()) == []
    finally:
        subprocess.run(["umount", str(full)])


def test_a_failed_save_is_blamed_on_the_disk_only_when_the_disk_is_full(tmp_path, monkeypatch,
                                                                          sample_path):
    import errno

    import pymeshlab

    from meshlab_spectral.errors import MeshError
    from meshlab_spectral.meshlab import io as msio

    class FailingSave(pymeshlab.MeshSet):
        def save_current_mesh(self, path, **kw):
            with open(path, "wb") as fh:
                fh.write(b"partial")
            raise pymeshlab.PyMeshLabException("Output Stream Error")

    ms = FailingSave()
    ms.load_new_mesh(sample_path)
    free = {"blocks": 10 ** 6}

    class _Stat:
        f_frsize = 4096

        @property
        def f_bavail(self):
            return free["blocks"]

    monkeypatch.setattr(msio.os, "statvfs", lambda folder: _Stat())
    with pytest.raises(MeshError, match="Output Stream Error"):
        msio.save_meshset(ms, tmp_path / "a.ply")
    free["blocks"] = 3
    with pytest.raises(OSError) as e:
        msio.save_meshset(ms, tmp_path / "b.ply")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "b.ply")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_batch_into_a_read_only_place_is_a_usage_error(tmp_path, sample_path):
    ro = tmp_path / "ro"
    if os.geteuid() != 0 or not _tiny_file_system(ro, read_only=True):
        pytest.skip("needs root to mount a read-only tmpfs")
    try:
        (tmp_path / "in").mkdir()
        shutil.copy(sample_path, tmp_path / "in" / "m.ply")
        r = run(["batch", "in", str(ro / "out"), "-q"], tmp_path)
        assert r.returncode == 2 and "cannot create the output folder" in r.stderr, r.stderr
        assert "internal error" not in r.stderr
    finally:
        subprocess.run(["umount", str(ro)])


def test_a_one_part_result_says_why_and_what_to_try(tmp_path, chain_ply):
    # fandisk, beetle and woody came out as 1 part without a word.
    import re

    v, f = synthetic.uv_sphere(1.0, 24, 32)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    ms.save_current_mesh(str(tmp_path / "ball.ply"))
    r = run(["segment", "ball.ply", "o.ply", "--json", "o.json", "-q"], tmp_path)
    summary = json.loads((tmp_path / "o.json").read_text())
    assert r.returncode == 0 and summary["n_segments"] == 1
    assert "1 part:" in r.stderr and "--preset cad" in r.stderr and "-k 8" in r.stderr
    assert summary["hint"] in r.stderr
    # The numbers said are the whole mesh's refused cut and the threshold it failed.
    said = re.search(r"scored ([0-9.e+-]+), above max_score=([0-9.]*[0-9])", r.stderr)
    kind, score = summary["whole_cut"]
    assert kind == "cut" and said, r.stderr
    assert float(said.group(1)) == float(f"{score:.3g}")
    assert score > float(said.group(2)) == summary["params"]["max_score"]
    two = run(["segment", chain_ply, "p.ply", "--json", "p.json", "-q"], tmp_path)
    assert json.loads((tmp_path / "p.json").read_text())["n_segments"] > 1
    assert "1 part" not in two.stderr and json.loads((tmp_path / "p.json").read_text())["hint"] == ""
    counted = run(["segment", "ball.ply", "q.ply", "-k", "1", "-q"], tmp_path)
    assert "1 part:" not in counted.stderr  # asked for: nothing to explain


_ENDLESS_SMOOTHING = ('<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name="Laplacian Smooth">\n'
                      '  <Param name="stepSmoothNum" type="RichInt" value="2000000000"/>\n'
                      ' </filter>\n</FilterScript>\n')


def test_run_stops_at_its_time_limit_inside_a_native_filter(tmp_path, chain_ply):
    # 'run' had no time limit, and a native filter does not return to Python until done.
    (tmp_path / "s.mlx").write_text(_ENDLESS_SMOOTHING)
    r = run(["run", "s.mlx", chain_ply, "o.ply", "--timeout", "2"], tmp_path, timeout=120)
    assert r.returncode != 0 and "time limit of 2 s reached" in r.stderr, r.stderr
    assert not (tmp_path / "o.ply").exists()
    assert [p.name for p in tmp_path.iterdir() if "tmp" in p.name] == []


def test_sigterm_ends_run_while_a_native_filter_runs(tmp_path, chain_ply):
    # The package's SIGTERM handler waited for pymeshlab: SIGTERM was ignored for minutes.
    import signal
    import time

    (tmp_path / "s.mlx").write_text(_ENDLESS_SMOOTHING)
    proc = subprocess.Popen([CLI, "run", "s.mlx", str(chain_ply), "o.ply"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(4)  # loaded, validated, inside the smoothing
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("SIGTERM did not end the run within 30 s")
    assert proc.returncode != 0 and not (tmp_path / "o.ply").exists()


def test_two_quick_interrupts_end_cleanly(tmp_path, sample_path):
    # A second signal during the clean-up of the first ended in a bare KeyboardInterrupt.
    import signal
    import time

    for i, delay in enumerate((0.2, 0.5, 0.8, 1.1)):
        out = tmp_path / f"o{i}.ply"
        proc = subprocess.Popen([CLI, "segment", str(sample_path), str(out), "--seg",
                                 str(tmp_path / f"o{i}.seg"), "-q"], cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGINT):
            if proc.poll() is None:
                proc.send_signal(sig)
            time.sleep(0.002)
        _, err = proc.communicate(timeout=60)
        assert "Traceback" not in err, err
        if proc.returncode == -signal.SIGTERM:  # still starting Python: nothing was written
            assert not out.exists() and err == ""
            continue
        assert proc.returncode in (0, 130), (proc.returncode, err)
        if proc.returncode == 130:
            assert "interrupted" in err
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_main_in_process_leaves_the_package_logger_as_it_was(sample_path, tmp_path, capsys):
    # cli.main(["-v", ...]) left the package logger at INFO for the rest of the caller's run.
    import logging

    from meshlab_spectral.cli import main

    logger = logging.getLogger("meshlab_spectral")
    before = (logger.level, list(logger.handlers))
    assert main(["info", sample_path, "-v"]) == 0
    assert (logger.level, list(logger.handlers)) == before


def test_an_interrupt_seen_as_an_import_error_is_reported_as_interrupted(sample_path, monkeypatch,
                                                                          capsys):
    # A signal during the import of a compiled module surfaces as "ImportError:
    # initialization failed"; the command said "internal error ... a bug" and exited 1.
    import signal

    from meshlab_spectral.cli import main, process

    def interrupted_import(args):
        try:
            process._terminate(signal.SIGTERM, None)
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None

    monkeypatch.setitem(process.COMMANDS, "info", interrupted_import)
    before = {num: signal.getsignal(num) for num in (signal.SIGTERM, signal.SIGINT)}
    assert main(["info", sample_path]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert {num: signal.getsignal(num) for num in before} == before
    # The next command starts unsignalled: a real bug is still called one.

    def bug(args):
        raise ImportError("a missing module")

    monkeypatch.setitem(process.COMMANDS, "info", bug)
    assert main(["info", sample_path]) == 1
    assert "internal error" in capsys.readouterr().err
