import itertools

import numpy as np
import pytest

from meshlab_spectral.evaluation import metrics as ev
from meshlab_spectral.core import synthetic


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


def brute_consistency(a, b):
    n = len(a)
    if len(set(a)) in (1, n) or len(set(b)) in (1, n):
        return 0.0, 0.0
    def e(x, y, i):
        rx = set(np.flatnonzero(x == x[i]))
        ry = set(np.flatnonzero(y == y[i]))
        return len(rx - ry) / len(rx)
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
    v, f = synthetic.uv_sphere(1.0, 40, 48)
    z = v[f].mean(axis=1)[:, 2]
    me = ev.MeshEvaluator(v, f)
    eq = (z > 0).astype(int)
    shifted = (z > 0.3).astype(int)
    assert me.compare(eq, eq)["CD"] == 0
    cd = me.compare(eq, shifted)["CD"]
    # the cuts are about 0.3 apart along the surface, radius ~1
    assert 0.2 < cd < 0.45
    assert np.isnan(me.compare(np.zeros(len(f), int), eq)["CD"])


def test_npri_sign_and_range():
    rng = np.random.default_rng(0)
    refs = [np.repeat([0, 1, 2], 20), np.repeat([0, 1, 2, 3], 15)]
    good = np.repeat([0, 1, 2], 20)
    bad = rng.integers(0, 3, 60)
    p0 = np.mean([ev.same_segment_fraction(r) for r in refs])
    assert ev.npri(good, refs, p0) > 0.5
    assert ev.npri(bad, refs, p0) < ev.npri(good, refs, p0)
    assert -1 <= ev.npri(bad, refs, p0) <= 1


def test_human_consistency_leave_one_out():
    v, f = synthetic.uv_sphere(1.0, 20, 24)
    z = v[f].mean(axis=1)[:, 2]
    refs = [(z > t).astype(int) for t in (-0.1, 0.0, 0.1)]
    me = ev.MeshEvaluator(v, f)
    h = me.human_consistency(refs, p0=0.5)
    direct = np.mean([me.compare(refs[0], refs[1])["RI_error"], me.compare(refs[0], refs[2])["RI_error"]])
    assert h["RI_error"] > 0 and set(h) == set(ev.METRICS)
    assert me.evaluate(refs[0], refs[1:], 0.5)["RI_error"] == pytest.approx(direct)
