import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from meshlab_spectral.runs.batch import load_manifest, run_batch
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


def test_resume_after_the_batch_is_killed(tmp_path, sample_path):
    src = make_inputs(tmp_path / "in", sample_path, 6)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "meshlab_spectral.cli", "batch", str(src), str(out), "-k", "4",
           "-j", "1", "-q"]
    proc = subprocess.Popen(cmd, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        man = load_manifest(str(out))
        if sum(e.get("status") == "done" for e in man.values()) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    man = load_manifest(str(out))
    done_before = {k for k, e in man.items() if e["status"] == "done"}
    assert 2 <= len(done_before) < 6
    # every final-name output is complete: it is either absent or a readable mesh
    import pymeshlab
    for f in out.glob("*.ply"):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(f))
        assert ms.current_mesh().face_number() == 9408
    s = run_batch(str(src), str(out), PARAMS, jobs=2)
    assert s.failed == 0 and s.skipped == len(done_before) and s.done == 6 - len(done_before)
    assert all(e["status"] == "done" for e in load_manifest(str(out)).values())
    assert not list(out.glob(".tmp-*"))


def _slow_then_segment(path, outputs, params):
    time.sleep(1.0)
    from meshlab_spectral.runs.batch import segment_file
    return segment_file(path, outputs, params)


def test_dask_local_cluster_with_a_killed_worker(tmp_path, sample_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from meshlab_spectral import batch

    src = make_inputs(tmp_path / "in", sample_path, 6)
    out = tmp_path / "out"
    monkeypatch.setattr(batch, "segment_file", _slow_then_segment)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        killed = []

        def progress(done, total):
            if done == 1 and not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])

        s = run_batch(str(src), str(out), PARAMS, fmt="seg", dask_client=client, progress=progress)
    assert killed
    assert s.failed == 0 and s.done == 6
    man = load_manifest(str(out))
    assert sorted(man) == [f"m{i}.ply" for i in range(6)]
    assert all(e["status"] == "done" for e in man.values())
    for i in range(6):
        assert np.loadtxt(out / f"m{i}.seg", dtype=int).max() == 3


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
