import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from meshlab_spectral.runs.batch import run_batch
from meshlab_spectral.runs.manifest import load_manifest
from meshlab_spectral.cli import main

PARAMS = {"n_segments": 4}  # the CLI defaults for everything else


def make_inputs(folder, sample_path, n=4):
    os.makedirs(folder, exist_ok=True)
    for i in range(n):
        shutil.copy(sample_path, folder / f"m{i}.ply")
    return folder


def test_batch_with_corrupt_file_and_point_cloud(tmp_path, sample_path):
    src = make_inputs(tmp_path / "in", sample_path, 2)
    (src / "corrupt.off").write_text("OFF\n3 1 0\n0 0")
    (src / "cloud.off").write_text("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
    out = tmp_path / "out"
    code = main(["batch", str(src), str(out), "-k", "4", "--format", "both", "-j", "2", "-q"])
    assert code == 1  # some failed
    man = load_manifest(str(out))
    assert man["m0.ply"]["status"] == "done" and man["m1.ply"]["status"] == "done"
    assert man["corrupt.off"]["status"] == "failed" and man["cloud.off"]["status"] == "failed"
    assert "no faces" in man["cloud.off"]["error"]
    assert (out / "m0.ply").exists() and (out / "m0.seg").exists()
    assert "corrupt.off" in (out / "failures.txt").read_text()
    # a rerun skips everything that is done, and keeps the failures (counted once)
    before = os.stat(out / "m0.ply").st_mtime_ns
    s = run_batch(str(src), str(out), {**PARAMS}, jobs=1, fmt="both")
    assert (s.done, s.skipped, s.failed, s.failed_before, s.total) == (0, 2, 0, 2, 4)
    assert not s.ok
    assert os.stat(out / "m0.ply").st_mtime_ns == before


def test_changed_input_or_parameters_are_redone(tmp_path, sample_path):
    src = make_inputs(tmp_path / "in", sample_path, 2)
    out = tmp_path / "out"
    assert run_batch(str(src), str(out), PARAMS, jobs=1, fmt="seg").done == 2
    assert run_batch(str(src), str(out), {**PARAMS, "n_segments": 5}, jobs=1, fmt="seg").done == 2
    assert np.loadtxt(out / "m0.seg", dtype=int).max() == 4
    os.remove(out / "m1.seg")  # a lost output is redone
    assert run_batch(str(src), str(out), {**PARAMS, "n_segments": 5}, jobs=1, fmt="seg").done == 1
    # a changed input is redone, the unchanged one skipped
    import pymeshlab
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(src / "m0.ply"))
    ms.compute_coord_by_function(x="x*2")
    ms.save_current_mesh(str(src / "m0.ply"))
    s = run_batch(str(src), str(out), {**PARAMS, "n_segments": 5}, jobs=1, fmt="seg")
    assert (s.done, s.skipped) == (1, 1)


_BLOCKER = """
import os, time
def _block():
    from meshlab_spectral.meshlab import io
    real = io.load_mesh_file
    def load(path):
        if os.path.basename(str(path)).startswith("zz_block"):
            with open(os.environ["MLS_TEST_BLOCKED"], "w") as fh:
                fh.write(str(os.getpid()))
            while True:  # until killed
                time.sleep(0.5)
        return real(path)
    io.load_mesh_file = load
_block()
"""


def test_resume_after_the_batch_is_killed(tmp_path, sample_path):
    # Deterministic: the last input blocks forever once a worker starts it, so
    # the kill comes exactly when the first four meshes are done.
    src = make_inputs(tmp_path / "in", sample_path, 4)
    shutil.copy(sample_path, src / "zz_block.ply")
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_BLOCKER)
    blocked = tmp_path / "blocked"
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": f"{hook}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "MLS_TEST_BLOCKED": str(blocked)}
    cmd = [sys.executable, "-m", "meshlab_spectral", "batch", str(src), str(out), "-k", "4",
           "-j", "1", "-q"]
    proc = subprocess.Popen(cmd, start_new_session=True, env=env, cwd=tmp_path)
    deadline = time.time() + 300
    while not blocked.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert blocked.exists(), "the blocking mesh was never reached"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    man = load_manifest(str(out))
    assert sorted(k for k, e in man.items() if e["status"] == "done") == [f"m{i}.ply" for i in range(4)]
    # every final-name output is complete: a readable mesh with all its faces
    import pymeshlab
    for f in out.glob("*.ply"):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(f))
        assert ms.current_mesh().face_number() == 9408
    os.remove(src / "zz_block.ply")
    s = run_batch(str(src), str(out), PARAMS, jobs=2)
    assert (s.failed, s.skipped, s.done) == (0, 4, 0)
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]


def _block_first_attempt(path, outputs, params, threads=1):
    """m0's first attempt blocks until its worker is killed; every call records its pid."""
    marker = os.path.join(os.path.dirname(outputs[0]), "..", "m0-first-attempt")
    if os.path.basename(path) == "m0.ply" and not os.path.exists(marker):
        with open(marker, "w") as fh:
            fh.write(str(os.getpid()))
        while True:
            time.sleep(0.5)
    from meshlab_spectral.runs.batch import segment_file
    return {**segment_file(path, outputs, params, threads), "pid": os.getpid()}


def test_dask_redoes_the_meshes_of_a_killed_worker(tmp_path, sample_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    import threading

    from meshlab_spectral.runs import batch

    src = make_inputs(tmp_path / "in", sample_path, 4)
    out = tmp_path / "out"
    monkeypatch.setattr(batch, "segment_file", _block_first_attempt)
    marker = tmp_path / "m0-first-attempt"
    killed = []

    def killer():
        deadline = time.time() + 300
        while not marker.exists() and time.time() < deadline:
            time.sleep(0.1)
        pid = int(marker.read_text())
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        t = threading.Thread(target=killer)
        t.start()
        s = run_batch(str(src), str(out), PARAMS, fmt="seg", dask_client=client)
        t.join()
    assert killed and s.failed == 0 and s.done == 4
    man = load_manifest(str(out))
    assert all(e["status"] == "done" for e in man.values())
    # m0 was lost with the killed worker and redone by another one
    assert man["m0.ply"]["pid"] != killed[0]
    for i in range(4):
        assert np.loadtxt(out / f"m{i}.seg", dtype=int).max() == 3


def test_batch_cli_with_dask(tmp_path, sample_path):
    distributed = pytest.importorskip("distributed")
    src = make_inputs(tmp_path / "in", sample_path, 2)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        code = main(["batch", str(src), str(tmp_path / "out"), "-k", "3", "--format", "seg",
                     "--dask", cluster.scheduler_address, "-q"])
    assert code == 0
    assert np.loadtxt(tmp_path / "out" / "m1.seg", dtype=int).max() == 2


def test_dask_relative_out_after_a_bad_mesh_lands_in_the_callers_folder(tmp_path, sample_path,
                                                                        monkeypatch):
    # Outputs are absolute before they reach a worker, and a worker's pymeshlab
    # load error comes back as a plain exception (pymeshlab's own types abort
    # the client that unpickles them).
    distributed = pytest.importorskip("distributed")
    src = make_inputs(tmp_path / "in", sample_path, 2)
    (src / "a_garbage.stl").write_bytes(b"not an stl" * 10)
    monkeypatch.chdir(tmp_path)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        s = run_batch("in", "out/x", PARAMS, fmt="seg", dask_client=client)
    assert (s.done, s.failed) == (2, 1)
    assert (tmp_path / "out" / "x" / "m0.seg").exists() and (tmp_path / "out" / "x" / "m1.seg").exists()
    assert not (tmp_path / "in" / "out").exists()
    man = load_manifest(str(tmp_path / "out" / "x"))
    assert "MeshError" in man["a_garbage.stl"]["error"]


@pytest.mark.parametrize("own", [".meshlab-spectral.lock", "manifest.jsonl"])
def test_a_symlink_planted_in_out_is_refused_not_followed(tmp_path, sample_path, own):
    from meshlab_spectral.errors import ParameterError

    src, out = tmp_path / "in", tmp_path / "out"
    make_inputs(src, sample_path, n=1)
    out.mkdir()
    target = tmp_path / "precious.txt"
    target.write_text("keep me\n")
    os.symlink(target, out / own)
    with pytest.raises(ParameterError, match="symbolic link"):
        run_batch(str(src), str(out), PARAMS, jobs=1, fmt="seg")
    assert target.read_text() == "keep me\n"
    assert not list(out.glob("*.seg"))


def test_a_hand_edited_record_cannot_drop_an_input(tmp_path, sample_path, capsys):
    # A record whose output points at another input made the batch treat that input as one
    # of its own outputs and skip it without a word; such records are reported, ignored and
    # dropped at compaction, and every input is segmented.
    src = make_inputs(tmp_path / "in", sample_path, 3)
    out = tmp_path / "out"
    out.mkdir()
    forged = {"input": "m0.ply", "source": str(src / "m0.ply"), "key": "x", "status": "done",
              "outputs": [{"path": str(src / "m1.ply"), "size": 1, "sha256": "0"}]}
    no_source = {"input": "ghost.ply", "status": "failed", "error": "?"}
    (out / "manifest.jsonl").write_text(json.dumps(forged) + "\n" + json.dumps(no_source) + "\n")
    s = run_batch(str(src), str(out), PARAMS, jobs=1, fmt="seg")
    assert (s.done, s.total) == (3, 3)
    assert any("outside" in p for p in s.problems) and any("no absolute source" in p
                                                           for p in s.problems)
    lines = (out / "manifest.jsonl").read_text().splitlines()
    assert sorted(json.loads(x)["input"] for x in lines) == ["m0.ply", "m1.ply", "m2.ply"]
    # the batch's own records pass its own check: a rerun skips everything, no warning
    again = run_batch(str(src), str(out), PARAMS, jobs=1, fmt="seg")
    assert (again.done, again.skipped, again.problems) == (0, 3, [])


def test_batch_threads_reach_each_segmentation(tmp_path, sample_path, monkeypatch):
    # batch --threads was accepted and ignored: every mesh ran with one BLAS thread.
    import meshlab_spectral.cli as cli
    import meshlab_spectral.meshlab.filter as filt
    import meshlab_spectral.runs.batch as batch

    seen = {}
    real_run_batch = batch.run_batch

    def spy_run_batch(*args, **kwargs):
        seen["run_batch"] = kwargs.get("threads")
        return real_run_batch(*args, **kwargs)

    monkeypatch.setattr(batch, "run_batch", spy_run_batch)
    src = make_inputs(tmp_path / "in", sample_path, 1)
    assert cli.main(["batch", str(src), str(tmp_path / "out"), "-k", "3", "--threads", "2",
                     "-j", "1", "-q"]) == 0
    assert seen["run_batch"] == 2
    real_apply = filt.apply

    def spy_apply(*args, **kwargs):
        seen["apply"] = kwargs.get("threads")
        return real_apply(*args, **kwargs)

    monkeypatch.setattr(filt, "apply", spy_apply)
    batch.segment_file(str(src / "m0.ply"), [str(tmp_path / "x.seg")], batch.normalize_params(PARAMS),
                       threads=2)
    assert seen["apply"] == 2


def test_batch_computes_no_finer_levels_and_writes_the_labels_a_segment_call_gives(
        tmp_path, sample_path, monkeypatch):
    # Oracle: the in-process call with the preset's exploration of finer levels; the
    # batch's outputs (the chosen labels only) must not depend on whether it explored.
    import meshlab_spectral as mls
    import meshlab_spectral.runs.batch as batch
    from meshlab_spectral.meshlab import fileio

    ms = mls.load_meshset(sample_path)
    full = mls.apply(ms, n_segments=None).segmentation
    seen = {}
    import meshlab_spectral.meshlab.filter as filt
    real_apply = filt.apply

    def spy_apply(*args, **kwargs):
        res = real_apply(*args, **kwargs)
        seen["levels"] = res.segmentation.n_levels
        return res

    out = tmp_path / "m.seg"
    monkeypatch.setattr(filt, "apply", spy_apply)
    rec = batch.segment_file(sample_path, [str(out)], batch.normalize_params({"n_segments": None}))
    assert full.n_levels > full.n_segments, "the sample should have explored levels"
    assert seen["levels"] == full.n_segments  # nothing past the chosen count
    assert rec["n_segments"] == full.n_segments
    assert np.array_equal(fileio.read_seg(str(out)), full.labels)
