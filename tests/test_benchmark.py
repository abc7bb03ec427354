import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymeshlab
import pytest

from meshlab_spectral.testing import synthetic
from meshlab_spectral.evaluation import benchmark
from meshlab_spectral.cli import main
from meshlab_spectral.isolation.pool import run_tasks

from conftest import face_centers


def make_dataset(root):
    """Two tiny models in the benchmark layout, with three 'human' segmentations each."""
    os.makedirs(root / "off")
    rows = ["id\tcategory\tk"]
    for mid, n_balls in ((1, 2), (2, 3)):
        v, f, necks = synthetic.sphere_chain(n_balls, n_rings=60, n_around=24)
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
        ms.save_current_mesh(str(root / "off" / f"{mid}.off"))
        z = face_centers(v, f)[:, 2]
        segdir = root / "seg" / "Benchmark" / str(mid)
        os.makedirs(segdir)
        for j, shift in enumerate((0.0, 0.1, -0.1)):
            lab = np.searchsorted(np.asarray(necks) + shift, z)
            np.savetxt(segdir / f"{mid}_{j}.seg", lab, fmt="%d")
        rows.append(f"{mid}\tChain\t{n_balls}")
    (root / "nseg_test.tsv").write_text("\n".join(rows) + "\n")
    return root


def test_benchmark_cli_writes_report(tmp_path):
    data = make_dataset(tmp_path / "data")
    out = tmp_path / "out"
    code = main(["benchmark", "--data", str(data), "--out", str(out), "--jobs", "2"])
    assert code == 0
    res = json.loads((out / "results.json").read_text())
    for obj in ("overall", "categories", "models"):
        assert obj in res
    for k in ("RI_error", "HD", "Rm", "Rf", "CD", "GCE", "LCE", "NPRI"):
        assert k in res["overall"] and k in res["models"]["1"] and k in res["categories"]["Chain"]
    # obvious parts: the method is close to the humans, far better than None
    assert res["overall"]["RI_error"] < 0.1
    assert res["references"]["None"]["overall"]["RI_error"] > 0.3
    assert res["references"]["Human"]["overall"]["RI_error"] < 0.1
    assert np.isnan(res["references"]["None"]["overall"]["CD"])
    assert (out / "1.seg").exists() and (out / "2.seg").exists()
    labels = np.loadtxt(out / "2.seg", dtype=int)
    assert len(set(labels)) == 3
    md = (out / "results.md").read_text()
    assert "| Human |" in md and "| None |" in md and "| Every |" in md
    assert (out / "ri_by_category.png").stat().st_size > 1000


def test_benchmark_lists_failures(tmp_path):
    data = make_dataset(tmp_path / "data")
    (data / "off" / "2.off").write_text("OFF\n3 1 0\n0 0 0\n")  # truncated
    out = tmp_path / "out"
    summary, failures = benchmark.run_benchmark(str(data), str(out), "paper", jobs=1)
    assert [f["id"] for f in failures] == ["2"]
    assert "2" not in summary["models"] and "1" in summary["models"]
    assert json.loads((out / "results.json").read_text())["failures"][0]["id"] == "2"


def _crash(x):
    if x == "die":
        os.abort()
    if x == "hang":
        import time
        time.sleep(60)
    if x == "raise":
        raise ValueError("bad mesh")
    return x * 2


def test_pool_survives_crashes_timeouts_and_errors():
    tasks = [(k, (k,), {}) for k in ("a", "die", "b", "hang", "raise", "c")]
    res = {r.key: r for r in run_tasks(_crash, tasks, jobs=2, timeout=5)}
    assert res["a"].value == "aa" and res["b"].value == "bb" and res["c"].value == "cc"
    assert not res["die"].ok and "died" in res["die"].error
    assert not res["hang"].ok and "timed out" in res["hang"].error
    assert not res["raise"].ok and "bad mesh" in res["raise"].error


def _threads(_):
    return os.environ.get("OMP_NUM_THREADS")


def test_pool_workers_get_one_thread_and_the_caller_environment_is_restored(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    res = run_tasks(_threads, [(i, (i,), {}) for i in range(2)], jobs=2)
    assert [r.value for r in res] == ["1", "1"]
    assert "OMP_NUM_THREADS" not in os.environ
    # A value the caller set is passed through untouched.
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert run_tasks(_threads, [(0, (0,), {})], jobs=1)[0].value == "3"
    assert os.environ["OMP_NUM_THREADS"] == "3"


def test_pool_runs_a_function_of_the_script_without_touching_the_callers_modules(tmp_path):
    # A function defined in the script being run (its __main__) is imported from
    # the script's file in the worker; the caller's process neither runs the
    # script's top level a second time nor gets it in sys.modules.
    mark = tmp_path / "imports.txt"
    script = tmp_path / "my_pool_script.py"
    script.write_text(
        "import os, sys\n"
        "with open(os.environ['MARK'], 'a') as fh:\n"
        "    fh.write(f'{os.getpid()}\\n')\n"
        "from meshlab_spectral.isolation.pool import run_tasks\n"
        "def double(x):\n"
        "    return 2 * x\n"
        "if __name__ == '__main__':\n"
        "    res = run_tasks(double, [(i, (i,), {}) for i in range(3)], jobs=1)\n"
        "    print(sorted(r.value for r in res), 'my_pool_script' in sys.modules)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env=dict(os.environ, MARK=str(mark)))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.split() == ["[0,", "2,", "4]", "False"]
    pids = mark.read_text().split()
    assert pids.count(str(proc.pid)) == 1        # the caller ran its top level once
    assert len(pids) == 2                        # and the one worker once


def test_run_choice_script_medoid_and_oracle(tmp_path):
    """benchmarks/run_choice.py: the medoid is the run closest to the others, the oracle the best."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from meshlab_spectral.meshlab.fileio import write_seg

    # Three runs of one model: A and B agree, C is the odd one out but scores best.
    runs = {"A": ([0, 0, 1, 1], 0.30), "B": ([0, 0, 1, 0], 0.20), "C": ([0, 1, 0, 1], 0.10)}
    dirs = []
    for name, (labels, score) in runs.items():
        d = tmp_path / name
        d.mkdir()
        write_seg(labels, d / "7.seg")
        (d / "results.json").write_text(json.dumps(
            {"models": {"7": {"RI_error": score, "category": "Cup"}}}))
        dirs.append(str(d))
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "run_choice.py"
    out = subprocess.run([sys.executable, str(script)] + dirs, capture_output=True, text=True,
                         check=True).stdout
    row = next(line for line in out.splitlines() if line.startswith("Cup")).split()
    # first = A (0.30); medoid = B (its labels are nearest to both others); oracle = C (0.10).
    assert [float(x) for x in row[1:]] == [0.30, 0.20, 0.10]


def test_run_choice_script_names_a_missing_file(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    for name in ("A", "B"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(
            {"models": {"7": {"RI_error": 0.1, "category": "Cup", "n_faces": 4}}}))
    (tmp_path / "A" / "7.seg").write_text("0\n0\n1\n1\n")  # B has no 7.seg
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "run_choice.py"
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "A"), str(tmp_path / "B")],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert str(tmp_path / "B" / "7.seg") in run.stderr and "Traceback" not in run.stderr


def test_human_row_matches_a_hand_computed_value(tmp_path):
    # A tetrahedron with three "people": r0 = 0011, r1 = 0111, r2 = 0001.
    # 1-RI: (r0, r1) = 3/6, (r0, r2) = 3/6, (r1, r2) = 4/6; leave-one-out means
    # 1/2, 7/12, 7/12 -> the Human row is 5/9.
    root = tmp_path / "data"
    (root / "off").mkdir(parents=True)
    (root / "off" / "7.off").write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                                         "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n")
    seg = root / "seg" / "Benchmark" / "7"
    seg.mkdir(parents=True)
    for j, lab in enumerate(("0011", "0111", "0001")):
        (seg / f"7_{j}.seg").write_text("\n".join(lab) + "\n")
    (root / "nseg_x.tsv").write_text("id\tcategory\tk\n7\tTet\t2\n")
    summary, failures = benchmark.run_benchmark(str(root), str(tmp_path / "out"), "paper", jobs=1)
    assert not failures
    assert summary["references"]["Human"]["overall"]["RI_error"] == pytest.approx(5 / 9)
    # None (one segment) against the three: same-pair disagreement 4/6, 3/6, 3/6
    assert summary["references"]["None"]["overall"]["RI_error"] == pytest.approx((4 + 3 + 3) / 18)


def test_benchmark_reads_a_tar_archive_and_unpacks_only_the_ids_asked(tmp_path):
    import tarfile

    data = make_dataset(tmp_path / "psb")
    archive = tmp_path / "psb-test.tar.xz"
    with tarfile.open(archive, "w:xz") as tf:
        tf.add(data / "off", arcname="off")
        tf.add(data / "seg", arcname="seg")
    (tmp_path / "nseg_test.tsv").write_text((data / "nseg_test.tsv").read_text())
    out = tmp_path / "out"
    assert main(["benchmark", "--data", str(archive), "--out", str(out), "--ids", "2",
                 "--no-references", "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert list(res["models"]) == ["2"]
    unpacked = out / ".data" / "psb-test"
    assert (unpacked / "off" / "2.off").exists() and not (unpacked / "off" / "1.off").exists()


def test_split_script_takes_the_first_five_ids_of_each_category_from_the_data_table(tmp_path):
    """benchmarks/split.py reads the table that comes with the data (not a path
    relative to the checkout): ids sorted numerically within each category."""
    table = tmp_path / "nseg_dev.tsv"
    rows = ["id\tcategory\tk"] + [f"{i}\tA\t3" for i in (12, 3, 7, 1, 100, 5, 9)] \
        + [f"{i}\tB\t2" for i in (40, 20, 30)]
    table.write_text("\n".join(rows) + "\n")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "split.py"
    out = subprocess.run([sys.executable, str(script), str(table)], capture_output=True,
                         text=True, check=True, cwd=tmp_path).stdout.split("\n")
    assert out[0] == "tune: 1,3,5,7,9,20,30,40"
    assert out[1] == "holdout: 12,100"
