"""The hierarchy as an output: --levels, --parts, the --json tree, as a user types them."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

CLI = shutil.which("meshlab-spectral", path=os.path.dirname(sys.executable)) or "meshlab-spectral"


def run(*args, cwd):
    return subprocess.run([CLI, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_levels_parts_and_tree(sample_path, tmp_path):
    plyfile = pytest.importorskip("plyfile")
    (tmp_path / "parts").mkdir()
    r = run("segment", sample_path, "o.ply", "--levels", "all", "--seg", "o.seg", "--json",
            "o.json", "--parts", "parts/{stem}_{i}.ply", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o.json").read_text())
    tree, k = summary["tree"], summary["n_segments"]
    levels = summary["levels_written"]
    assert levels == list(range(1, tree["levels"] + 1)) and tree["levels"] > k  # automatic: finer too
    # A second PLY reader sees one face property per level, each with exactly K labels.
    faces = plyfile.PlyData.read(str(tmp_path / "o.ply"))["face"].data
    for lv in levels:
        assert np.unique(faces[f"segment_k{lv}"]).size == lv
    assert np.array_equal(faces[f"segment_k{k}"], faces["segment"])
    # .seg: one column per level, one line per face
    cols = np.loadtxt(tmp_path / "o.seg", dtype=int, comments="#")
    assert cols.shape == (9408, len(levels))
    assert np.array_equal(cols[:, levels.index(k)], faces["segment"].astype(int))
    # one mesh per part, together all the faces, each with one label
    parts = sorted((tmp_path / "parts").glob("human_*.ply"))
    assert len(parts) == k
    sizes = [plyfile.PlyData.read(str(p))["face"].count for p in parts]
    assert sum(sizes) == 9408 and sorted(sizes) == sorted(np.bincount(faces["segment"].astype(int)))
    # the tree: parents and children agree, leaves of the chosen level map onto 0..k-1
    nodes = {n["id"]: n for n in tree["nodes"]}
    for n in nodes.values():
        for c in n["children"]:
            assert nodes[c]["parent"] == n["id"]
        if n["children"]:
            assert sum(nodes[c]["faces"] for c in n["children"]) == n["faces"]
    assert nodes[0]["faces"] == 9408 and sorted(tree["labels"].values()) == list(range(k))
    # nothing is written when a part file exists already
    again = run("segment", sample_path, "o2.ply", "--parts", "parts/{stem}_{i}.ply", cwd=tmp_path)
    assert again.returncode == 5 and not (tmp_path / "o2.ply").exists()


def test_bad_level_and_pattern_specs_are_usage_errors(sample_path, tmp_path):
    for args in (("--levels", "0..3"), ("--levels", "three"), ("--parts", "p_{k}.ply"),
                 ("--parts", "p.ply")):
        r = run("segment", sample_path, "o.ply", *args, cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, (args, r.stderr)
    assert not (tmp_path / "o.ply").exists()


def _wild_models():
    """The archive of ../shared/wild's classic models (None when not on this machine)."""
    here = os.path.dirname(os.path.abspath(__file__))
    archive = os.path.join(here, "..", "..", "shared", "wild", "wild-dev.tar.xz")
    return archive if os.path.exists(archive) else None


#: One hierarchy for every count (an option; README "Parts that follow the shape").
ONE = {"one_hierarchy": True, "forced_score": 0.2}


def test_a_count_gives_exactly_that_level_of_the_automatic_run(sample_path):
    # One hierarchy: segment(-k K) must equal labels_at(K) of the automatic run for
    # every K the automatic run recorded (the viewer's slider shows the same parts).
    from meshlab_spectral.meshlab.filter import segment_meshset

    auto = segment_meshset(sample_path, None, **ONE)
    assert auto.n_levels > auto.n_segments  # finer levels recorded too
    for k in range(1, auto.n_levels + 1):
        fixed = segment_meshset(sample_path, k, **ONE)
        assert fixed.n_segments == k
        assert np.array_equal(fixed.labels, auto.labels_at(k)), k


def test_the_consensus_keeps_a_count_at_the_automatic_level(sample_path):
    # With several coarsenings the medoid is chosen on levels 2..8 whatever the count:
    # -k K is still level K of the automatic run (a choice made at level K would not be).
    from meshlab_spectral.meshlab.filter import segment_meshset

    options = dict(ONE, consensus=3)
    auto = segment_meshset(sample_path, None, **options)
    for k in sorted({2, 3, 5, 8, auto.n_segments}):
        fixed = segment_meshset(sample_path, k, **options)
        assert np.array_equal(fixed.labels, auto.labels_at(k)), k


@pytest.mark.skipif(_wild_models() is None, reason="../shared/wild is not on this machine")
@pytest.mark.parametrize("name", ["cow.obj", "spot.obj", "teapot.obj", "alligator.obj",
                                  "beetle.obj", "fandisk.obj"])
def test_a_count_gives_the_automatic_level_on_the_classic_models(tmp_path, name):
    # The same with one hierarchy on the classic models as they are found.
    import tarfile

    from meshlab_spectral.meshlab.filter import segment_meshset
    from meshlab_spectral.meshlab.io import load_mesh_file

    with tarfile.open(_wild_models()) as tar:
        tar.extract(name, tmp_path, filter="data")
    loaded = load_mesh_file(str(tmp_path / name))
    auto = segment_meshset(loaded.meshset, None, face_groups=loaded.face_of_triangle, **ONE)
    for k in sorted({2, 3, 5, 8, auto.n_segments} & set(range(1, auto.n_levels + 1))):
        fixed = segment_meshset(loaded.meshset, k, face_groups=loaded.face_of_triangle, **ONE)
        assert np.array_equal(fixed.labels, auto.labels_at(k)), k


def test_parts_that_would_replace_another_output_are_refused_before_any_work(sample_path,
                                                                             tmp_path):
    # --parts 'q{i}.ply' --json q1.ply used to replace part 1 with the JSON (and --seg r0.ply
    # part 0), exit 0; the collision is known from the pattern before the number of parts is.
    shutil.copy(sample_path, tmp_path / "p3.ply")
    cases = [("o.ply", "--parts", "q{i}.ply", "--json", "q1.ply"),
             ("o.ply", "--parts", "r{i}.ply", "--seg", "r0.seg".replace(".seg", ".ply")),
             ("s7.ply", "--parts", "s{i}.ply"),
             ("o.ply", "--parts", "p{i}.ply", "--overwrite")]  # the input, even with --overwrite
    for args in cases:
        r = run("segment", "p3.ply", *args, cwd=tmp_path)
        assert r.returncode == 2 and "would write" in r.stderr, (args, r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p3.ply"]


def test_pattern_could_write_matches_exactly_the_names_fill_pattern_makes():
    from meshlab_spectral.meshlab.mlx import fill_pattern, pattern_could_write

    for pattern, stem in (("q{i}.ply", "x"), ("{stem}_{i}.ply", "a b"), ("{i}_{stem}_{i}.obj", "m")):
        for i in (0, 7, 12):
            assert pattern_could_write(pattern, stem, fill_pattern(pattern, i, stem))
    assert not pattern_could_write("q{i}.ply", "x", "q01.ply")  # fill_pattern never pads
    assert not pattern_could_write("q{i}.ply", "x", "q.ply")
    assert not pattern_could_write("{i}_{stem}_{i}.obj", "m", "1_m_2.obj")
    assert not pattern_could_write("q{i}.ply", "x", "qa.ply")


def test_levels_beyond_the_hierarchy_are_named_not_skipped_silently(sample_path, tmp_path):
    r = run("segment", sample_path, "o.ply", "--levels", "3,100000", "--json", "o.json",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o.json").read_text())
    n = summary["tree"]["levels"]
    assert summary["levels_written"] == [3]
    assert f"--levels 100000: the hierarchy has levels 1..{n} only" in r.stderr
    assert any("100000" in note for note in summary["notes"])


def test_the_result_keeps_the_inputs_up_axis(tmp_path):
    # A y-up OBJ segmented into a PLY was drawn from above by render and view (PLY means
    # z up by convention); the result now says y up in its header.
    plyfile = pytest.importorskip("plyfile")
    import pymeshlab

    from meshlab_spectral.testing import synthetic
    from meshlab_spectral.meshlab.meshfile import up_axis_for
    from meshlab_spectral.runs.batch import run_batch

    v, f, _ = synthetic.sphere_chain(2, n_rings=20, n_around=12)
    (tmp_path / "in").mkdir()
    obj = tmp_path / "in" / "chain.obj"
    obj.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                   + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    r = run("segment", obj, "o.ply", "--parts", "p{i}.ply", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for out in ("o.ply", "p0.ply"):
        assert "up_axis y" in plyfile.PlyData.read(str(tmp_path / out)).comments
        assert up_axis_for(tmp_path / out) == "y"
    ms = pymeshlab.MeshSet()  # still a PLY pymeshlab reads, every face there
    ms.load_new_mesh(str(tmp_path / "o.ply"))
    assert ms.current_mesh().face_number() == len(f)
    drawn = run("render", "o.ply", "o.png", "-v", cwd=tmp_path)
    assert "drawing with y up" in drawn.stderr, drawn.stderr
    run_batch(str(tmp_path / "in"), str(tmp_path / "b"), {"n_segments": 2}, jobs=1)
    assert up_axis_for(tmp_path / "b" / "chain.ply") == "y"
    again = run("segment", "o.ply", "z.ply", cwd=tmp_path)  # a PLY in: its own axis goes on
    assert again.returncode == 0 and up_axis_for(tmp_path / "z.ply") == "y"
    assert up_axis_for(tmp_path / "in" / "chain.obj") == "y"


def test_segment_computes_finer_levels_only_when_an_output_reads_them(sample_path, tmp_path,
                                                                        monkeypatch):
    # Oracle: the same command with --json (whose tree holds the finer levels): the labels
    # written without it are those of the automatic level, and only --json/--levels explore.
    import meshlab_spectral.meshlab.filter as filt
    from meshlab_spectral.cli import main
    from meshlab_spectral.meshlab import fileio

    seen = []
    real_apply = filt.apply

    def spy_apply(*args, **kwargs):
        res = real_apply(*args, **kwargs)
        seen.append(res.segmentation.n_levels - res.segmentation.n_segments)
        return res

    monkeypatch.setattr(filt, "apply", spy_apply)
    plain, tree = tmp_path / "a.seg", tmp_path / "b.seg"
    assert main(["segment", sample_path, str(tmp_path / "a.ply"), "--seg", str(plain), "-q"]) == 0
    assert main(["segment", sample_path, str(tmp_path / "b.ply"), "--seg", str(tree), "--json",
                 str(tmp_path / "b.json"), "-q"]) == 0
    assert main(["segment", sample_path, str(tmp_path / "c.ply"), "--levels", "all", "-q"]) == 0
    assert seen[0] == 0 and seen[1] > 0 and seen[2] > 0
    assert np.array_equal(fileio.read_seg(str(plain)), fileio.read_seg(str(tree)))
    levels = json.load(open(tmp_path / "b.json"))["tree"]["levels"]
    assert levels > json.load(open(tmp_path / "b.json"))["tree"]["chosen"]
