import numpy as np
import pymeshlab
import pytest
import scipy.sparse as sp

import meshlab_spectral as ms_
from meshlab_spectral import MeshError, ParameterError
from meshlab_spectral.testing import synthetic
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


def test_a_preset_that_measures_curvature_itself_does_not_run_pymeshlabs_filter(
        sample_path, monkeypatch):
    # surface reads the curvature of the dihedral angles, never pymeshlab's: the
    # MeshSet path must not spend the filter's time (or risk its crashes), and its
    # labels are those of the core fed any curvatures at all (zeros here).
    import meshlab_spectral.meshlab.filter as flt
    from meshlab_spectral.core.repair import prepare_mesh
    from meshlab_spectral.core.segmentation import segment_prepared

    calls = []
    real = flt.principal_curvatures
    monkeypatch.setattr(flt, "principal_curvatures",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    seg = segment_meshset(sample_path, 6, preset="surface")
    assert calls == [] and seg.timings["curvature"] < 0.05
    mset = ms_.load_meshset(sample_path)
    m = mset.current_mesh()
    prep = prepare_mesh(m.vertex_matrix(), m.face_matrix(), "human")
    rng = np.random.default_rng(0)
    k = rng.normal(size=prep.vertices.shape[0])
    core = segment_prepared(prep, k, k - 1.0, 6, "surface")
    assert np.array_equal(seg.labels, core.labels)
    segment_meshset(sample_path, 6)  # the default reads pymeshlab's curvatures
    assert calls == [1]
    with pytest.raises(ParameterError, match="unknown curvature method 'bogus'"):
        segment_meshset(sample_path, 6, preset="surface", curvature_method="bogus")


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
    assert "curvature is computed on a copy split" in " ".join(seg.notes)
    # surface does not run pymeshlab's filter, and its notes do not say it did
    fixed_scale = segment_meshset(pymeshlab.Mesh(v, f), 2, preset="surface")
    assert "non-manifold" in " ".join(fixed_scale.notes)
    assert "curvature" not in " ".join(fixed_scale.notes)
    assert seg.labels.shape == (len(f),)
    half = len(f) // 2
    # the two glued spheres end up in different segments
    assert len(set(seg.labels[:half])) == 1 and len(set(seg.labels[half:])) == 1
    assert seg.labels[0] != seg.labels[-1]


def _groups(sub_a, sub_b, weak_inside_a):
    """Group A = two sub-cliques of ``sub_a`` nodes joined by an edge of
    ``weak_inside_a``; group B = one clique of ``sub_b`` nodes; a weak bridge."""
    n_a = 2 * sub_a
    n = n_a + sub_b
    w = np.zeros((n, n))
    w[:sub_a, :sub_a] = 1.0
    w[sub_a:n_a, sub_a:n_a] = 1.0
    w[n_a:, n_a:] = 1.0
    np.fill_diagonal(w, 0)
    w[sub_a - 1, sub_a] = w[sub_a, sub_a - 1] = weak_inside_a
    w[n_a - 1, n_a] = w[n_a, n_a - 1] = 0.001
    return sp.csr_matrix(w), n_a


def test_requested_count_is_reached_through_the_fallback_cut():
    from meshlab_spectral.core.recursive import recursive_bisection

    # Coarse nodes of unequal size (node_faces): each group is 5 nodes, one of
    # 10 faces and four of 1. Parts need 6 faces: after the bridge, every sweep
    # cut of a group leaves fewer than 6 faces on a side, so it is rejected; with
    # 3 segments asked, the cheapest rejected cut is taken instead of stopping
    # short.
    w = np.zeros((10, 10))
    w[:5, :5] = 1.0
    w[5:, 5:] = 1.0
    np.fill_diagonal(w, 0)
    w[4, :4] = w[:4, 4] = 0.02
    w[4, 5] = w[5, 4] = 0.001
    faces = np.array([10, 1, 1, 1, 1, 10, 1, 1, 1, 1])
    h = recursive_bisection(sp.csr_matrix(w), 3, min_faces=6, node_faces=faces,
                            split_order="cheeger")
    from meshlab_spectral.core.bisection import best_cut

    assert sorted(h.splits[0].sizes) == [14, 14]
    second = h.splits[1]
    assert min(second.sizes) < 6  # a cut the minimum part size had rejected
    # ... and it is the cheaper of the two groups' unconstrained best cuts.
    a = sp.csr_matrix(w)
    best = []
    for idx in (np.arange(5), np.arange(5, 10)):
        mask, ratio, *_ = best_cut(a[idx][:, idx])
        best.append((ratio, set(idx[mask].tolist()), set(idx[~mask].tolist())))
    ratio, side1, side2 = min(best, key=lambda t: t[0])
    made = {frozenset(h.nodes[c].faces.tolist()) for c in second.children}
    assert made == {frozenset(side1), frozenset(side2)}
    assert second.ratio == pytest.approx(ratio)
    # Without a count, a rejected cut is never made.
    assert recursive_bisection(sp.csr_matrix(w), None, min_faces=6, node_faces=faces,
                               max_score=np.inf).max_segments == 2


def test_paper_order_splits_the_part_with_most_faces_cheeger_order_the_cheapest():
    from meshlab_spectral.core.recursive import recursive_bisection
    from meshlab_spectral.core.presets import PRESETS

    # After the bridge: group A (10 nodes: two 5-cliques on a weak edge, cheap
    # to cut) and group B (a uniform 14-clique). "faces" (the paper's order)
    # splits B, the bigger one; "cheeger" splits A, the cheaper one.
    a, n_a = _groups(5, 14, 0.05)
    by_faces = recursive_bisection(a, 3, split_order="faces")
    by_ratio = recursive_bisection(a, 3, split_order="cheeger")
    node_b = [c for c in by_faces.splits[0].children if by_faces.nodes[c].faces.size == 14][0]
    assert by_faces.splits[1].node == node_b
    node_a = [c for c in by_ratio.splits[0].children if by_ratio.nodes[c].faces.size == n_a][0]
    assert by_ratio.splits[1].node == node_a and sorted(by_ratio.splits[1].sizes) == [5, 5]
    assert PRESETS["paper"]["split_order"] == "faces"


def test_paper_preset_feeds_the_published_weights_to_the_graph(monkeypatch):
    # End to end: curvatures chosen so that some faces are in the hyperbolic band
    # (0.25, 0.5] and others not; the paper's graph has exactly 0.1 for pairs with
    # both faces in the band and 1 elsewhere.
    from meshlab_spectral.core import shape_index, stages

    v, f = synthetic.uv_sphere(1.0, 8, 10)
    z = v[:, 2]
    # k1 >= k2 with k1 = 0.3, k2 = -1 (SI 0.42, in the band) on the upper half,
    # convex (SI 1) below.
    k1 = np.where(z > 0, 0.3, 1.0)
    k2 = np.where(z > 0, -1.0, 1.0)
    seen = {}
    real = stages._same_pattern

    def spy(links, weights, n):
        # The similarity graph's weights (then the plain lengths, same links).
        seen["links"], seen["w"] = links, np.asarray(weights[0])
        return real(links, weights, n)

    monkeypatch.setattr(stages, "_same_pattern", spy)
    seg = ms_.segment(v, f, k1, k2, n_segments=2, preset="paper")
    fk1, fk2 = shape_index.face_principal_curvatures(f, k1, k2)
    si = shape_index.shape_index(fk1, fk2)
    band = (si > 0.25) & (si <= 0.5) & ~seg.flat
    p, q = seen["links"].pairs[:, 0], seen["links"].pairs[:, 1]
    expected = np.where(band[p] & band[q], 0.1, 1.0)
    assert band.any() and (~band).any()
    assert np.array_equal(seen["w"], expected)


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
                     edge_length=False, volume="degree", balance=1.0,
                     n_vectors=2, normalize_rows=True, multi_sweep=False, split_order="faces",
                     forced_balance=None, curvature_scale=0.0, refine_rounds=0,
                     min_fragment_fraction=0.0, coarsen=0, min_fraction=0.0)
    assert {k: p[k] for k in published} == published


@pytest.mark.parametrize("option, value, message", [
    ("balance", -1, "must be > 0"),
    ("balance", "x", "must be a number"),
    ("n_vectors", 2.5, "must be an integer"),
    ("edge_length", 1, "must be true or false"),
    ("band", (0.5, 0.2), "0 <= lo < hi <= 1"),
    ("band", "x", "a pair of numbers"),
    ("band_curvedness", (1.5, 0.5), "0 <= lo < hi < inf"),
    ("band_curvedness", (0.5, float("inf")), "0 <= lo < hi < inf"),
    ("band_curvedness", 3, r"a pair of numbers \(lo, hi\) or null"),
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
    from meshlab_spectral.core import presets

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
    from meshlab_spectral.core.hierarchy import Hierarchy, HierarchyNode, Split

    # root(0) -> 1, 2 (score 1.0); 1 -> 3, 4 (score 0.5); 2 -> 5, 6 (score 2.0); 5 -> 7, 8 (0.1)
    nodes = [HierarchyNode(i, -1, np.arange(1), 1.0, 0) for i in range(9)]
    mk = lambda node, a, b, score: Split(node, (a, b), 0.0, score, 0.0, (1, 1), (1.0, 1.0), "cut")
    h = Hierarchy(n_faces=1, nodes=nodes, splits=[mk(0, 1, 2, 1.0), mk(1, 3, 4, 0.5),
                                                   mk(2, 5, 6, 2.0), mk(5, 7, 8, 0.1)])
    assert h.splits_at_score(0.9) == []          # the root split is above: nothing below counts
    assert h.splits_at_score(1.0) == [0, 1]      # 5 -> 7, 8 scores 0.1 but its parent split is not kept
    assert h.splits_at_score(2.0) == [0, 1, 2, 3]


@pytest.mark.parametrize("options", [
    {"band_rule": "none"}, {"volume": "area", "forced_score": 3.5}, {"split_order": "area"},
    {"split_order": "faces"}, {"multi_sweep": False}, {"forced_balance": None},
    {"edge_length": False}, {"refine_rounds": 0}, {"coarsen": 0}, {"link_components": False},
])
def test_every_option_of_the_ablation_gives_the_requested_count(sample_path, options):
    seg = segment_meshset(sample_path, 7, **options)
    assert seg.n_segments == 7 and seg.labels.shape == (9408,)
    assert seg.params == {**seg.params, **options}


def test_presets_cannot_be_changed_by_accident():
    from meshlab_spectral.core.presets import PRESETS

    with pytest.raises(TypeError):
        PRESETS["paper"]["band_weight"] = 0.5
    with pytest.raises(TypeError):
        PRESETS["mine"] = {}


def test_segmentations_compare_without_raising(chain):
    v, f, _ = chain
    k1, k2 = principal_curvatures(v, f)
    a = ms_.segment(v, f, k1, k2, n_segments=3)
    b = ms_.segment(v, f, k1, k2, n_segments=3)
    assert (a == a) and not (a == b)  # identity: arrays do not make == ambiguous
    assert np.array_equal(a.labels, b.labels)


def test_an_automatic_run_is_the_prefix_of_a_deep_run_up_to_the_first_unnatural_cut(sample_path):
    # What benchmarks/auto_rules.py relies on to score thresholds offline: with
    # stop_rule="first", the automatic result is the deep hierarchy's splits up
    # to (not including) the first cut scoring above max_score, capped at
    # max_segments parts.
    deep = segment_meshset(sample_path, None, max_score=np.inf, explore=1.0, max_segments=40)
    splits = deep.hierarchy.splits
    for t, cap in ((0.1, 12), (0.2, 12), (0.2, 5), (0.3, 40)):
        n = next((i for i, s in enumerate(splits) if s.kind != "component" and s.score > t),
                 len(splits))
        auto = segment_meshset(sample_path, None, max_score=t, max_segments=cap)
        expected = min(n + 1, cap)
        assert auto.n_segments == expected, (t, cap)
        assert np.array_equal(auto.labels, deep.labels_at(expected)), (t, cap)


def test_a_dumbbell_with_one_bulb_meshed_16x_finer_is_cut_at_the_same_neck():
    # The same surface, one half refined twice by midpoint subdivision (16x the
    # faces there): the cut into 2 and 3 parts must not move with the density.
    from scipy.spatial import cKDTree

    from meshlab_spectral.evaluation import rand_index_error

    v, f, _ = synthetic.sphere_chain(2, n_rings=30, n_around=20)   # along z, neck at z = 0
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    ms.compute_selection_by_condition_per_face(condselect="z0 > 0 && z1 > 0 && z2 > 0")
    ms.meshing_surface_subdivision_midpoint(iterations=2, threshold=pymeshlab.PercentageValue(0.0),
                                            selected=True)
    m = ms.current_mesh()
    v2, f2 = m.vertex_matrix(), m.face_matrix()
    assert len(f2) > 6 * len(f)
    z1, z2 = face_centers(v, f)[:, 2], face_centers(v2, f2)[:, 2]
    _, near = cKDTree(face_centers(v, f)).query(face_centers(v2, f2))
    for k in (2, 3):
        a = ms_.segment(v, f, *principal_curvatures(v, f), n_segments=k)
        b = ms_.segment(v2, f2, *principal_curvatures(v2, f2), n_segments=k)
        assert rand_index_error(a.labels[near], b.labels) < 0.03, k
        if k == 2:  # the bulbs are the two parts on both meshes
            for lab, z in ((a.labels, z1), (b.labels, z2)):
                assert len(set(lab[z < -0.3])) == 1 and len(set(lab[z > 0.3])) == 1
                assert lab[z < -0.3][0] != lab[z > 0.3][0]
    # The paper's recipe is not density-independent (and stays so): it splits the
    # part with the most faces next, which at 3 parts is the finely meshed bulb.
    a = ms_.segment(v, f, *principal_curvatures(v, f), n_segments=3, preset="paper")
    b = ms_.segment(v2, f2, *principal_curvatures(v2, f2), n_segments=3, preset="paper")
    assert rand_index_error(a.labels[near], b.labels) > 0.3
    assert len(set(b.labels[z2 > 0.3])) == 2 and len(set(b.labels[z2 < -0.3])) == 1


@pytest.mark.parametrize("n", [4, 9, 16])
def test_a_box_comes_out_as_its_six_sides_at_any_tessellation(n):
    # CAD-like shapes: flat sides meeting at sharp edges are the parts people
    # draw. A 1 x 2 x 3 box (its sides meshed at different densities, as the
    # grid is n x n on each) gets its six sides with the cad preset,
    # automatically and at k = 6.
    from meshlab_spectral.core.dual_graph import face_normals

    v, f = synthetic.box((1.0, 2.0, 3.0), n)
    nrm = face_normals(v, f)
    side = np.argmax(np.abs(nrm), axis=1) * 2 + (nrm.max(axis=1) > 0.5)
    assert len(set(side)) == 6
    k1, k2 = principal_curvatures(v, f)
    for k in (None, 6):
        seg = ms_.segment(v, f, k1, k2, n_segments=k, preset="cad")
        assert seg.n_segments == 6, (n, k)
        for lab in range(6):
            assert len(set(side[seg.labels == lab])) == 1, (n, k, lab)
    # The default has no sharp lines and does not find the sides automatically
    # (a box has no concave crease and no hyperbolic region to mark its edges).
    assert ms_.segment(v, f, k1, k2).n_segments < 6


def test_threads_limit_blas_inside_the_call_and_come_back(chain, monkeypatch):
    # A mutation that ignored threads= left the whole suite green.
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import meshlab_spectral.core.segmentation as segmentation

    def blas_threads():
        return [p["num_threads"] for p in threadpoolctl.threadpool_info()
                if p["user_api"] == "blas"]

    outside = blas_threads()
    if not outside or max(outside) < 2:
        pytest.skip("BLAS runs one thread here already")
    seen = []
    real = segmentation._segment

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(segmentation, "_segment", spy)
    v, f, _ = chain
    k1 = k2 = np.zeros(len(v))
    segmentation.segment(v, f, k1, k2, n_segments=2, threads=1)
    segmentation.segment(v, f, k1, k2, n_segments=2, threads=None)
    assert seen[0] == [1] * len(outside) and seen[1] == outside
    assert blas_threads() == outside


def test_labels_are_numbered_in_order_of_each_parts_first_face(sample_path):
    # The README and the .seg files promise it (label 0 is face 0's part, ...); numbering by
    # an internal value instead passed the suite.
    import meshlab_spectral as mls
    from meshlab_spectral.core.hierarchy import canonical_labels

    assert canonical_labels(np.array([7, 7, 3, 9, 3, 1])).tolist() == [0, 0, 1, 2, 1, 3]
    # Both paths (small non-negative ids, and any other ids) against a dictionary oracle.
    rng = np.random.default_rng(3)
    for ids in (rng.integers(0, 40, 500), rng.integers(-5, 5, 300), rng.integers(0, 2**40, 50)):
        seen: dict = {}
        expected = [seen.setdefault(int(x), len(seen)) for x in ids]
        assert canonical_labels(ids).tolist() == expected
    seg = mls.segment_meshset(mls.load_meshset(sample_path), 6)
    for k in (3, 6):
        labels = seg.labels_at(k)
        _, first = np.unique(labels, return_index=True)
        assert np.all(np.diff(first) > 0) and labels[0] == 0


def test_degenerate_and_duplicate_faces_take_the_label_of_the_part_they_lie_on(chain):
    v, f, necks = chain
    k1, k2 = principal_curvatures(v, f)
    base = ms_.segment(v, f, k1, k2, n_segments=3).labels
    z = face_centers(v, f)[:, 2]
    # Faces in the part farthest from face 0's: a copy of one, and a degenerate face
    # (a repeated corner) on the corners of another.
    far = np.flatnonzero(base != base[0])
    far = far[np.argsort(-np.abs(z[far] - z[0]))][:2]
    extra = np.array([f[far[0]], [f[far[1], 0], f[far[1], 1], f[far[1], 1]]])
    g = np.vstack([f, extra])
    seg = ms_.segment(v, g, k1, k2, n_segments=3)
    assert any("1 duplicate faces" in n for n in seg.notes)
    assert any("have zero area" in n for n in seg.notes)
    assert np.array_equal(seg.labels[:f.shape[0]], base)   # the working mesh is the same
    assert seg.labels[f.shape[0]] == base[far[0]] != base[0]
    assert seg.labels[f.shape[0] + 1] == base[far[1]] != base[0]


def test_an_inside_out_mesh_gets_the_shape_index_of_the_outward_one(chain):
    # Every face reversed: pymeshlab's curvature on it has the opposite sign (a ball
    # reads as a cup); the working copy is turned outward and the sign turned with it.
    v, f, _ = chain
    inv = f[:, ::-1].copy()
    k1, k2 = principal_curvatures(v, f)
    k1i, k2i = principal_curvatures(v, inv)
    assert np.mean(k1i + k2i) < 0 < np.mean(k1 + k2)
    out = ms_.segment(v, f, k1, k2, n_segments=3)
    turned = ms_.segment(v, inv, k1i, k2i, n_segments=3)
    si, si_inv = out.shape_index, turned.shape_index
    both = np.isfinite(si) & np.isfinite(si_inv)
    assert both.mean() > 0.9
    # pymeshlab's curvature of the reversed faces is the negation up to its own rounding
    # (0.003 here); without the sign turn the shape index is inverted (1 - SI: about 0.99).
    assert np.abs(si[both] - si_inv[both]).max() < 0.02
    assert np.mean(turned.labels == out.labels) > 0.95


def test_overlapping_calls_in_two_threads_give_the_caller_its_blas_threads_back(chain):
    # Two segment() calls overlapping in two threads left OpenBLAS at 1 thread for good:
    # the second call saved the first one's limit as the original.
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import threading

    from meshlab_spectral.core.segmentation import blas_threads

    def blas():
        return [p["num_threads"] for p in threadpoolctl.threadpool_info()
                if p["user_api"] == "blas"]

    outside = blas()
    if not outside or max(outside) < 2:
        pytest.skip("BLAS runs one thread here already")
    # The overlap A in, B in, A out, B out, made deterministic with events.
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    inside = {}

    def first():
        with blas_threads(1):
            inside["a"] = blas()
            a_in.set()
            b_in.wait(10)
        a_out.set()

    def second():
        a_in.wait(10)
        with blas_threads(1):
            b_in.set()
            a_out.wait(10)
            inside["b after a left"] = blas()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    # (Inside, the limit a thread sees is OpenBLAS's business: after a limit was set and
    # restored in the main thread, a limit set in another thread reads as unset there.)
    assert blas() == outside
    # And real calls overlapping in two threads.
    v, f, _ = chain
    k = np.zeros(len(v))
    runs = [threading.Thread(target=ms_.segment, args=(v, f, k, k, 2), kwargs={"threads": 1})
            for _ in range(2)]
    for t in runs:
        t.start()
    for t in runs:
        t.join(60)
    assert blas() == outside


def test_near_ties_go_to_the_cut_with_the_larger_smaller_side(monkeypatch):
    # Within a part: two sweeps give cuts of ratio 0.95 (a side of volume 1) and 1.0 (a
    # side of volume 2). The cheapest wins at near_tie=0; within 10 % the larger side does.
    from types import SimpleNamespace

    import meshlab_spectral.core.bisection as bisection
    from meshlab_spectral.core import recursive
    from meshlab_spectral.core.cheeger import SweepCut

    n = 6
    small, large = np.zeros(n, bool), np.zeros(n, bool)
    small[4], large[[4, 5]] = True, True
    sweeps = iter([SweepCut(small, 0.95, 0.95, (1.0, 40.0), 0.0),
                   SweepCut(large, 1.0, 2.0, (2.0, 39.0), 0.0)] * 2)
    monkeypatch.setattr(bisection, "cheeger_sweep", lambda *a, **k: next(sweeps))
    a = sp.csr_matrix(np.ones((n, n)) - np.eye(n))
    picked = [bisection.best_cut(a, n_vectors=3, multi_sweep=True, near_tie=t, solver="dense")[0]
              for t in (0.0, 0.1)]
    assert np.array_equal(picked[0], small) and np.array_equal(picked[1], large)

    # Between parts: leaf 1's cut (ratio 0.95) cuts off 1 of its area, leaf 2's (ratio 1.0)
    # 3 of it: leaf 2 goes first only with near_tie, and never for a ratio 20 % higher.
    def front(near_tie, ratio2):
        mask1, mask2 = np.array([True, False, False]), np.array([True, True, True, False])
        cands = {1: SimpleNamespace(mask=mask1, ratio=0.95, kind="cut", score=0.1),
                 2: SimpleNamespace(mask=mask2, ratio=ratio2, kind="cut", score=0.1)}
        nodes = {1: SimpleNamespace(faces=np.array([0, 1, 2])),
                 2: SimpleNamespace(faces=np.array([3, 4, 5, 6]))}
        fake = SimpleNamespace(candidate=cands.get, disconnected=lambda leaf: False,
                               area=np.array([1.0, 5, 5, 1, 1, 1, 5]),
                               hierarchy=SimpleNamespace(nodes=nodes),
                               rule=SimpleNamespace(near_tie=near_tie))
        # The frontier's own smaller-side area, on the fake's data.
        fake.smaller_side = lambda leaf: recursive.Frontier.smaller_side(fake, leaf)
        return fake

    for near_tie, ratio2, first in ((0.0, 1.0, 1), (0.1, 1.0, 2), (0.1, 1.2, 1)):
        order = [1, 2]
        if near_tie:
            recursive._tied_leaf_first(front(near_tie, ratio2), order, False)
        assert order[0] == first, (near_tie, ratio2)
