import itertools

import numpy as np
import pytest

from meshlab_spectral.evaluation import metrics as ev
from meshlab_spectral.testing import synthetic


def brute_ri_error(a, b):
    n = len(a)
    agree = sum((a[i] == a[j]) == (b[i] == b[j]) for i, j in itertools.combinations(range(n), 2))
    return 1 - agree / (n * (n - 1) / 2)


def brute_hamming(a, b, w):
    total = w.sum()
    def directed(x, y):  # sum over y's regions of the area outside their best x match
        s = 0.0
        for r in np.unique(y):
            inside = y == r
            best = max(w[inside & (x == q)].sum() for q in np.unique(x))
            s += w[inside].sum() - best
        return s / total
    rm, rf = directed(a, b), directed(b, a)
    return (rm + rf) / 2, rm, rf


def brute_consistency(a, b, w=None):
    n = len(a)
    w = np.ones(n) if w is None else w
    if len(set(a)) in (1, n) or len(set(b)) in (1, n):
        return 0.0, 0.0
    def e(x, y, i):
        rx = x == x[i]
        ry = y == y[i]
        return 1 - w[rx & ry].sum() / w[rx].sum()
    e12 = np.array([e(a, b, i) for i in range(n)])
    e21 = np.array([e(b, a, i) for i in range(n)])
    return min(e12.sum(), e21.sum()) / n, np.minimum(e12, e21).sum() / n


@pytest.mark.parametrize("seed", range(6))
def test_metrics_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 40
    a = rng.integers(0, 4, n)
    b = rng.integers(0, 6, n)
    w = rng.uniform(0.5, 2, n)
    assert ev.rand_index_error(a, b) == pytest.approx(brute_ri_error(a, b))
    assert ev.hamming_distance(a, b, w) == pytest.approx(brute_hamming(a, b, w))
    assert ev.consistency_error(a, b) == pytest.approx(brute_consistency(a, b))
    assert ev.consistency_error(a, b, w) == pytest.approx(brute_consistency(a, b, w))


@pytest.mark.parametrize("seed", range(4))
def test_rand_index_and_contingency_match_scikit_learn(seed):
    metrics = pytest.importorskip("sklearn.metrics")
    from sklearn.metrics.cluster import contingency_matrix

    rng = np.random.default_rng(10 + seed)
    a, b = rng.integers(0, 5, 300), rng.integers(0, 7, 300)
    assert 1 - ev.rand_index_error(a, b) == pytest.approx(metrics.rand_score(a, b))
    assert np.array_equal(ev.contingency(a, b).toarray(), contingency_matrix(a, b))


def test_identical_and_relabelled_segmentations_score_perfect():
    a = np.array([0, 0, 1, 1, 2, 2, 2])
    relabel = np.array([5, 5, 9, 9, 1, 1, 1])
    assert ev.rand_index_error(a, relabel) == 0
    assert ev.hamming_distance(a, relabel, np.ones(7)) == (0, 0, 0)
    assert ev.consistency_error(a, relabel) == (0, 0)
    assert ev.npri(a, [relabel, a], p0=0.3) == pytest.approx(1.0)


def test_one_segment_against_two_halves():
    n = 10
    one = np.zeros(n, int)
    halves = np.repeat([0, 1], 5)
    # pairs split by the reference: 25 of C(10,2) = 45
    assert ev.rand_index_error(one, halves) == pytest.approx(25 / 45)
    hd, rm, rf = ev.hamming_distance(one, halves, np.ones(n))
    # each half is covered by the single segment (no miss); the single segment
    # overlaps its best half by half the area (false alarm 0.5)
    assert (rm, rf) == (0.0, 0.5)
    # trivial cases: consistency error 0, as in the benchmark's code
    assert ev.consistency_error(one, halves) == (0, 0)


def test_refinement_has_zero_gce_but_positive_rand_error():
    coarse = np.repeat([0, 1], 6)
    fine = np.repeat([0, 1, 2, 3], 3)
    gce, lce = ev.consistency_error(fine, coarse)
    assert gce == 0 and lce == 0
    assert ev.rand_index_error(fine, coarse) > 0


def test_cut_discrepancy_on_a_sphere_split_at_two_heights():
    # On a UV sphere two latitude cuts are rings of vertices; every vertex of one
    # ring is the same meridian polyline away from the other ring.
    n_rings, n_around = 40, 48
    v, f = synthetic.uv_sphere(1.0, n_rings, n_around)
    z = v[f].mean(axis=1)[:, 2]
    me = ev.MeshEvaluator(v, f)
    # Ring r has z = v[1 + r * n_around, 2]; cutting at a ring's height leaves
    # that ring as the cut.
    rz = v[1:1 + n_rings * n_around:n_around, 2]
    i = int(np.argmin(np.abs(rz)))
    j = int(np.argmin(np.abs(rz - 0.3)))
    eq, shifted = (z > rz[i]).astype(int), (z > rz[j]).astype(int)
    ca, cb = me.cut(eq).vertices, me.cut(shifted).vertices
    assert {(x - 1) // n_around for x in ca} == {i} and {(x - 1) // n_around for x in cb} == {j}
    i, j = sorted((i, j))
    meridian = np.array([np.sqrt(1 - rz ** 2), np.zeros(n_rings), rz]).T  # azimuth 0
    path = np.linalg.norm(np.diff(meridian[i:j + 1], axis=0), axis=1).sum()
    assert me.compare(eq, shifted)["CD"] == pytest.approx(path / me.radius, rel=1e-9)
    assert me.compare(eq, eq)["CD"] == 0
    assert np.isnan(me.compare(np.zeros(len(f), int), eq)["CD"])


def test_cut_discrepancy_counts_cuts_the_other_segmentation_cannot_reach():
    # Two spheres: A cuts the first one, B cuts the first one the same way and
    # the second one too. B's second cut is unreachable from A's cuts: as the
    # benchmark's code, it counts FLT_MAX (it used to be dropped, giving CD = 0).
    v1, f1 = synthetic.uv_sphere(1.0, 12, 16)
    v = np.vstack([v1, v1 + [5, 0, 0]])
    f = np.vstack([f1, f1 + len(v1)])
    z = v[f].mean(axis=1)[:, 2]
    first = np.arange(len(f)) < len(f1)
    a = np.where(first, (z > 0).astype(int), 2)
    b = np.where(first, (z > 0).astype(int), 2 + (z > 0))
    cd = ev.MeshEvaluator(v, f).compare(a, b)["CD"]
    # FLT_MAX per unreachable vertex, as the benchmark's code: huge but finite (an
    # average with inf would be inf and poison every mean over models).
    assert np.isfinite(cd) and cd > 1e30


def test_npri_sign_and_range():
    rng = np.random.default_rng(0)
    refs = [np.repeat([0, 1, 2], 20), np.repeat([0, 1, 2, 3], 15)]
    good = np.repeat([0, 1, 2], 20)
    bad = rng.integers(0, 3, 60)
    p0 = np.mean([ev.same_segment_fraction(r) for r in refs])
    assert ev.npri(good, refs, p0) > 0.5
    assert ev.npri(bad, refs, p0) < ev.npri(good, refs, p0)
    assert -1 <= ev.npri(bad, refs, p0) <= 1


def test_npri_hand_computed():
    a = np.array([0, 0, 1, 1])
    refs = [np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1])]
    # RI(a, r0) = 1, RI(a, r1) = 3/6: PRI = 0.75; same-segment fractions 2/6 and
    # 3/6: Pbar = 5/12; E = 0.4 * 5/12 + 0.6 * 7/12 = 6.2/12.
    expected = (0.75 - 6.2 / 12) / (1 - 6.2 / 12)
    assert ev.npri(a, refs, p0=0.4) == pytest.approx(expected)
    assert ev.npri_from_terms(0.75, 5 / 12, 0.4) == pytest.approx(expected)


def test_consistency_error_area_variant_by_hand():
    # Faces 0, 1 | 2, 3 against 0 | 1, 2, 3 with areas 1, 3, 1, 1.
    a, b, w = np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1]), np.array([1.0, 3, 1, 1])
    # E(a, b, f): f0: 1 - 1/4, f1: 1 - 3/4, f2: 0, f3: 0 -> sum 1.0
    # E(b, a, f): f0: 0, f1: 1 - 3/5, f2: 1 - 1/5, f3: 1 - 1/5 -> sum 2.0
    gce, lce = ev.consistency_error(a, b, w)
    assert gce == pytest.approx(1.0 / 4)
    assert lce == pytest.approx((0 + min(0.25, 0.4) + 0 + 0) / 4)


def test_the_evaluator_reports_area_and_face_count_consistency_errors_by_their_names():
    # Four separate right triangles of areas 1, 3, 1, 1; the labelings of the hand
    # computation above. Area variant: GCE 1/4, LCE (0 + 0.25 + 0 + 0) / 4.
    # Face counts: E(a, b) = 1/2, 1/2, 0, 0 and E(b, a) = 0, 2/3, 1/3, 1/3:
    # GCE min(1, 4/3) / 4, LCE (0 + 1/2 + 0 + 0) / 4.
    legs = np.sqrt([2.0, 6.0, 2.0, 2.0])
    v = np.concatenate([[[0, 0, 10 * i], [s, 0, 10 * i], [0, s, 10 * i]] for i, s in enumerate(legs)])
    f = np.arange(12).reshape(4, 3)
    e = ev.MeshEvaluator(v, f)
    assert np.allclose(e.areas, [1, 3, 1, 1])
    m = e.compare(np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1]))
    assert m["GCE"] == pytest.approx(0.25) and m["LCE"] == pytest.approx(0.0625)
    assert m["GCE_faces"] == pytest.approx(0.25) and m["LCE_faces"] == pytest.approx(0.125)
