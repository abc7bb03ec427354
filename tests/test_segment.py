import numpy as np
import pymeshlab
import pytest

import meshlab_spectral as ms_
from meshlab_spectral import MeshError, ParameterError
from meshlab_spectral.core import synthetic
from meshlab_spectral.meshlab.curvature import principal_curvatures
from meshlab_spectral.meshlab.filter import segment_meshset

from conftest import face_centers


def test_sphere_chain_cuts_at_the_necks(chain):
    v, f, necks = chain
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=3)
    z = face_centers(v, f)[:, 2]
    assert seg.n_segments == 3
    ranges = sorted((z[seg.labels == i].min(), z[seg.labels == i].max()) for i in range(3))
    cuts = [(ranges[i][1] + ranges[i + 1][0]) / 2 for i in range(2)]
    assert np.allclose(cuts, necks, atol=0.25)
    # every segment is one ball: no label straddles a neck
    for lo, hi in ranges:
        assert not any(lo < n - 0.25 and hi > n + 0.25 for n in necks)


def test_sphere_chain_auto_stopping_finds_three_parts(chain):
    v, f, necks = chain
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=None, preset="paper")
    assert seg.n_segments == 3
    # The default preset also cuts at the concave creases on both ends of each
    # neck: every ball is one segment, and no segment spans a neck.
    seg = ms_.segment(v, f, k1, k2, n_segments=None)
    z = face_centers(v, f)[:, 2]
    balls = [z < necks[0] - 0.3, (z > necks[0] + 0.3) & (z < necks[1] - 0.3), z > necks[1] + 0.3]
    ball_labels = [set(seg.labels[b]) for b in balls]
    assert all(len(s) == 1 for s in ball_labels)
    assert len(set.union(*ball_labels)) == 3
    assert 3 <= seg.n_segments <= 5


def test_star_arms_are_segments(star_path):
    seg = segment_meshset(star_path, 5)
    mset = ms_.load_meshset(star_path)  # keep the MeshSet alive while using its mesh
    m = mset.current_mesh()
    c = face_centers(m.vertex_matrix(), m.face_matrix())
    dirs = {(1, 0), (-1, 0), (0, 1), (0, -1)}
    found = set()
    for i in range(5):
        mean = c[seg.labels == i].mean(axis=0)
        if np.hypot(mean[0], mean[1]) > 1.2:
            found.add((int(np.round(mean[0] / 1.7)), int(np.round(mean[1] / 1.7))))
            # an arm segment holds only that arm's faces (beyond the sphere)
            arm = c[seg.labels == i]
            assert (np.abs(arm[:, :2] @ np.array(mean[:2]) / np.hypot(*mean[:2])) > 0.8).mean() > 0.97
    assert found == dirs


def test_same_input_same_output_bit_for_bit(sample_path):
    a = segment_meshset(sample_path, 8)
    b = segment_meshset(sample_path, 8)
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(a.shape_index, b.shape_index, equal_nan=True)


def test_hierarchy_reads_off_coarser_levels(chain):
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    fine = ms_.segment(v, f, k1, k2, n_segments=6)
    for k in (1, 2, 3, 5):
        direct = ms_.segment(v, f, k1, k2, n_segments=k)
        assert np.array_equal(fine.labels_at(k), direct.labels)
    assert len(fine.hierarchy.splits) == 5
    s = fine.hierarchy.splits[0]
    assert s.sizes[0] + s.sizes[1] == len(f) and s.ratio > 0


def test_disconnected_components_are_split_first():
    v1, f1 = synthetic.uv_sphere(1.0, 16, 20)
    v2, f2 = synthetic.uv_sphere(0.5, 12, 16)
    v = np.vstack([v1, v2 + [5, 0, 0]])
    f = np.vstack([f1, f2 + len(v1)])
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=2)
    assert np.array_equal(np.bincount(seg.labels), [len(f1), len(f2)])
    assert seg.hierarchy.splits[0].kind == "component"
    auto = ms_.segment(v, f, k1, k2)
    assert auto.n_segments >= 2


def _curv(v):
    return np.zeros(len(v)), np.zeros(len(v))


def test_bad_input_messages():
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    with pytest.raises(MeshError, match="no faces"):
        ms_.segment(v, np.zeros((0, 3), int), *_curv(v))
    with pytest.raises(MeshError, match=r"index missing vertices"):
        ms_.segment(v, np.vstack([f, [[0, 1, len(v) + 3]]]), *_curv(v))
    bad = v.copy()
    bad[4] = np.nan
    with pytest.raises(MeshError, match="NaN or inf"):
        ms_.segment(bad, f, *_curv(v))
    # a zero-area face is segmented, not refused: it takes a neighbour's label
    vz = np.vstack([v, v[:1]])
    fz = np.vstack([f, [[0, len(v), 1]]])
    seg = ms_.segment(vz, fz, *_curv(vz), n_segments=2)
    assert seg.labels.shape == (len(fz),) and "zero area" in " ".join(seg.notes)
    with pytest.raises(MeshError, match="zero area.*strict"):
        ms_.segment(vz, fz, *_curv(vz), repair=False)
    with pytest.raises(ParameterError, match="between 1 and the number of faces"):
        ms_.segment(v, f, *_curv(v), n_segments=len(f) + 1)
    with pytest.raises(ParameterError, match="between 1"):
        ms_.segment(v, f, *_curv(v), n_segments=0)
    with pytest.raises(ParameterError, match="unknown preset"):
        ms_.segment(v, f, *_curv(v), preset="nope")
    with pytest.raises(ParameterError, match="unknown option"):
        ms_.segment(v, f, *_curv(v), colour="red")


def nonmanifold_mesh():
    # Two spheres glued along one edge: that edge is shared by four faces.
    v1, f1 = synthetic.uv_sphere(1.0, 10, 12)
    v2 = v1 * [1, 1, 1] + [0, 0, 0]
    # reflect the second copy so it touches at edge (a, b) of the first
    f = f1[0]
    a, b = f[1], f[2]
    mid = (v1[a] + v1[b]) / 2
    v2 = 2 * mid - v1  # point reflection through the edge midpoint
    f2 = f1[:, ::-1] + len(v1)
    v = np.vstack([v1, v2])
    faces = np.vstack([f1, f2])
    # weld the reflected edge's two vertices onto the original edge
    faces[faces == len(v1) + a] = b
    faces[faces == len(v1) + b] = a
    return v, faces


def test_nonmanifold_edges_are_segmented_and_refused_only_in_strict_mode():
    v, f = nonmanifold_mesh()
    with pytest.raises(MeshError, match="non-manifold edges.*strict"):
        segment_meshset(pymeshlab.Mesh(v, f), 2, repair=False)
    seg = segment_meshset(pymeshlab.Mesh(v, f), 2)
    assert "non-manifold" in " ".join(seg.notes)
    assert seg.labels.shape == (len(f),)
    half = len(f) // 2
    # the two glued spheres end up in different segments
    assert len(set(seg.labels[:half])) == 1 and len(set(seg.labels[half:])) == 1
    assert seg.labels[0] != seg.labels[-1]


def test_requested_count_is_reached_even_when_min_fraction_forbids_every_cut(chain):
    # Sides must hold 20 % of the faces: after the three balls no cut qualifies,
    # and the recursion falls back to the cheapest rejected cuts instead of failing.
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=4, preset="paper", min_fraction=0.2)
    assert seg.n_segments == 4


def _ellipsoid():
    # No part boundary anywhere: every cut of it is a forced one.
    return synthetic.revolution_mesh(lambda z: np.sqrt(np.clip(1 - (z / 2) ** 2, 0, None)),
                                     -2.0, 2.0, n_rings=64, n_around=48)


def test_forced_cut_takes_a_small_piece_instead_of_halving():
    v, f = _ellipsoid()
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=2)
    split = seg.hierarchy.splits[0]
    assert split.kind == "forced"
    assert min(split.sizes) < 0.1 * f.shape[0]
    # Without the rule the same cut halves the ellipsoid at its equator.
    plain = ms_.segment(v, f, k1, k2, n_segments=2, forced_balance=None)
    assert plain.hierarchy.splits[0].kind == "cut"
    assert min(plain.hierarchy.splits[0].sizes) > 0.4 * f.shape[0]
    # The automatic mode makes no such cut at all.
    assert ms_.segment(v, f, k1, k2, n_segments=None).n_segments == 1


def test_natural_cuts_are_not_forced(chain):
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=3)
    assert [s.kind for s in seg.hierarchy.splits] == ["cut", "cut"]


def test_paper_preset_is_the_published_method():
    from meshlab_spectral.core.presets import PRESETS

    p = PRESETS["paper"]
    published = dict(band=(0.25, 0.5), band_rule="both", band_weight=0.1, concavity=0.0,
                     convexity=0.0, edge_length=False, volume="degree", balance=1.0,
                     n_vectors=2, normalize_rows=True, multi_sweep=False, split_order="faces",
                     forced_balance=None, curvature_smoothing=0, refine_rounds=0,
                     min_fragment_fraction=0.0, coarsen=0, min_fraction=0.0, min_faces=1)
    assert {k: p[k] for k in published} == published


@pytest.mark.parametrize("option, value, message", [
    ("balance", -1, "must be > 0"),
    ("balance", "x", "must be a number"),
    ("n_vectors", 2.5, "must be an integer"),
    ("edge_length", 1, "must be true or false"),
    ("band", (0.5, 0.2), "0 <= lo < hi <= 1"),
    ("split_order", "largest", "must be one of"),
    ("forced_balance", float("nan"), "must be finite"),
])
def test_bad_option_values_are_refused_by_name(chain, option, value, message):
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    with pytest.raises(ParameterError, match=f"option {option}=.*{message}"):
        ms_.segment(v, f, k1, k2, n_segments=3, **{option: value})


def test_option_values_are_normalised(chain):
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    seg = ms_.segment(v, f, k1, k2, n_segments=3, n_vectors=np.int64(3), band=[0.25, 0.5],
                      forced_balance=None, max_score=float("inf"))
    assert seg.params["n_vectors"] == 3 and isinstance(seg.params["n_vectors"], int)
    assert seg.params["band"] == (0.25, 0.5) and seg.params["forced_balance"] is None


def test_every_option_has_a_doc_a_check_and_a_value_in_every_preset():
    from meshlab_spectral import presets

    for name, params in presets.PRESETS.items():
        assert set(params) == set(presets.OPTION_DOCS) == set(presets._CHECKS), name
        # preset values pass their own checks unchanged
        assert {k: presets._CHECKS[k](v) for k, v in params.items()} == params, name


def test_labels_at_gives_exactly_k_parts_at_every_level(sample_path):
    # Automatic runs used to merge fragments again at each level (a 27-part cow
    # gave 6 parts for labels_at(8)).
    auto = segment_meshset(sample_path)
    counted = segment_meshset(sample_path, 6)
    for seg in (auto, counted):
        assert seg.n_levels >= seg.n_segments
        for k in range(1, seg.n_levels + 1):
            assert len(np.unique(seg.labels_at(k))) == k
    assert np.array_equal(auto.labels_at(auto.n_segments), auto.labels)
    assert auto.n_levels > auto.n_segments  # finer levels were recorded too


def test_the_hierarchy_is_cut_at_a_score(star_path):
    seg = segment_meshset(star_path)
    t = seg.params["max_score"]
    assert np.array_equal(seg.labels_at_score(t), seg.labels)
    scores = sorted(s.score for s in seg.hierarchy.splits if s.kind != "component")
    counts = [len(np.unique(seg.labels_at_score(x))) for x in [0.0] + scores]
    assert counts == sorted(counts) and counts[0] == 1 and counts[-1] == seg.n_levels


def test_splits_at_score_keeps_a_split_only_below_its_kept_parent():
    from meshlab_spectral.core.recursive import Hierarchy, HierarchyNode, Split

    # root(0) -> 1, 2 (score 1.0); 1 -> 3, 4 (score 0.5); 2 -> 5, 6 (score 2.0); 5 -> 7, 8 (0.1)
    nodes = [HierarchyNode(i, -1, np.arange(1), 1.0, 0) for i in range(9)]
    mk = lambda node, a, b, score: Split(node, (a, b), 0.0, score, 0.0, (1, 1), (1.0, 1.0), "cut")
    h = Hierarchy(n_faces=1, nodes=nodes, splits=[mk(0, 1, 2, 1.0), mk(1, 3, 4, 0.5),
                                                   mk(2, 5, 6, 2.0), mk(5, 7, 8, 0.1)])
    assert h.splits_at_score(0.9) == []          # the root split is above: nothing below counts
    assert h.splits_at_score(1.0) == [0, 1]      # 5 -> 7, 8 scores 0.1 but its parent split is not kept
    assert h.splits_at_score(2.0) == [0, 1, 2, 3]
