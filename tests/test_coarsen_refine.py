import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import meshlab_spectral as mls
from meshlab_spectral.core import dual_graph as dg
from meshlab_spectral.testing import synthetic
from meshlab_spectral.core.cheeger import cheeger_ratio
from meshlab_spectral.core import chunks, coarsen
from meshlab_spectral.core.coarsen import aggregate_graph, coarsen_graph, row_argmax
from meshlab_spectral.evaluation import rand_index_error
from meshlab_spectral.meshlab.curvature import principal_curvatures
from meshlab_spectral.core.refine import merge_fragments, refine_boundaries


def sphere_graph():
    v, f = synthetic.uv_sphere(1.0, 30, 40)
    adj = dg.face_adjacency(f)
    w = np.random.default_rng(0).uniform(0.2, 1.0, adj.pairs.shape[0])
    return v, f, dg.similarity_matrix(adj, w, len(f))


def test_row_argmax():
    a = sp.csr_matrix(np.array([[0, 2, 5], [1, 0, 0], [0, 0, 0]], float))
    assert row_argmax(a).tolist() == [2, 0, -1]


@pytest.mark.parametrize("seed", [0, 1])
def test_aggregate_graph_is_the_dense_quotient(seed):
    # Oracle: P^T A P with a dense 0/1 matrix P, diagonal zeroed; groups in shuffled
    # order, one group with no entries outside itself, one group empty of nodes.
    rng = np.random.default_rng(seed)
    n, m = 40, 9
    dense = np.triu(rng.random((n, n)) * (rng.random((n, n)) < 0.2), 1)
    dense += dense.T
    groups = rng.permutation(np.arange(n) % (m - 1))
    lone = groups == 3
    dense[lone] = 0
    dense[:, lone] = 0
    dense[np.ix_(lone, lone)] = 0.5  # weights inside the group only
    np.fill_diagonal(dense, 0)
    p = np.zeros((n, m))
    p[np.arange(n), groups] = 1
    want = p.T @ dense @ p
    np.fill_diagonal(want, 0)
    got = aggregate_graph(sp.csr_matrix(dense), groups, m)
    assert got.shape == (m, m) and got.has_sorted_indices
    assert np.allclose(got.toarray(), want, rtol=1e-12, atol=0)
    assert got.nnz == np.count_nonzero(want)  # no stored zeros, no diagonal


def _matching_by_hand(dense, volume, area, max_area, passes=5):
    """Heavy-edge matching as its docstring states it, one node at a time."""
    import math

    n = dense.shape[0]

    def priority(i, j):
        lo, hi = min(i, j), max(i, j)
        h = ((lo * 2654435761) ^ (hi * 40503)) % 1000003
        w = dense[i, j] / math.sqrt(volume[i] * volume[j])
        return math.floor(math.log(max(w, 1e-300)) / math.log(1.25)) + h / 1000003

    def best(i, allowed):
        top, arg = -np.inf, -1
        for j in np.flatnonzero(dense[i]):  # in column order, the first of equals wins
            if allowed(i, j) and priority(i, j) > top:
                top, arg = priority(i, j), j
        return arg

    partner = [-1] * n
    for _ in range(passes):
        free = [p < 0 for p in partner]
        choice = [best(i, lambda i, j: free[j] and area[i] + area[j] <= max_area)
                  if free[i] else -1 for i in range(n)]
        for i in range(n):
            if choice[i] >= 0 and choice[choice[i]] == i:
                partner[i] = choice[i]
    rep = [min(i, p) if p >= 0 else i for i, p in enumerate(partner)]
    out = list(rep)
    for i in range(n):
        if partner[i] < 0:
            j = best(i, lambda i, j: area[i] + 2.0 * area[j] <= max_area)
            if j >= 0 and partner[j] >= 0:
                out[i] = rep[j]
    return np.unique(out, return_inverse=True)[1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_heavy_edge_matching_is_the_rule_done_by_hand(seed, monkeypatch):
    # Blocks of 7 rows, so every pass crosses block boundaries; some equal weights (ties).
    monkeypatch.setattr(chunks, "ROWS_PER_BLOCK", 7)
    monkeypatch.setattr(coarsen, "ROWS_PER_BLOCK", 7)
    rng = np.random.default_rng(seed)
    n = 60
    dense = np.triu(rng.choice([0.5, 1.0, 1.0, 2.0, 3.7], (n, n))
                    * (rng.random((n, n)) < 0.12), 1)
    dense += dense.T
    volume = dense.sum(axis=1) + 0.1
    area = rng.random(n)
    got = coarsen.heavy_edge_matching(sp.csr_matrix(dense), volume, area=area, max_area=1.2)
    assert np.array_equal(got, _matching_by_hand(dense, volume, area, 1.2))


def test_coarsening_preserves_cut_and_volume_exactly():
    v, f, a = sphere_graph()
    vol = np.asarray(a.sum(axis=1)).ravel()
    c = coarsen_graph(a, vol, np.ones(len(f)), target=200)
    assert c.adjacency.shape[0] <= 400 and c.adjacency.shape[0] < len(f) / 4
    assert np.allclose(c.volume.sum(), vol.sum())
    rng = np.random.default_rng(1)
    for _ in range(5):
        coarse_mask = rng.random(c.adjacency.shape[0]) < 0.5
        fine_mask = c.project(coarse_mask)
        assert cheeger_ratio(c.adjacency, coarse_mask, c.volume) == pytest.approx(
            cheeger_ratio(a, fine_mask, vol))
    # aggregates are connected pieces of the mesh
    for g in range(0, c.adjacency.shape[0], 37):
        idx = np.flatnonzero(c.groups == g)
        assert connected_components(a[idx][:, idx])[0] == 1


@pytest.mark.parametrize("equal_area", [False, True])
def test_a_coarsening_continued_from_shared_rounds_is_the_one_call_coarsening(equal_area):
    # The consensus shares the rounds down to 8 x target: with salt 0 the continued
    # coarsening must be the plain one (groups and weights bit for bit); another salt
    # must give other aggregates (else there is nothing to choose among).
    v, f, a = sphere_graph()
    vol = np.asarray(a.sum(axis=1)).ravel()
    area = np.random.default_rng(2).uniform(0.5, 1.5, len(f))
    one = coarsen_graph(a, vol, area, target=60, equal_area=equal_area)
    shared = coarsen_graph(a, vol, area, target=60, equal_area=equal_area, stop=480)
    assert shared.adjacency.shape[0] > one.adjacency.shape[0]
    go_on = coarsen_graph(None, None, None, 60, equal_area=equal_area, start=shared,
                          total_area=float(area.sum()))
    assert np.array_equal(go_on.groups, one.groups)
    assert (go_on.adjacency != one.adjacency).nnz == 0
    other = coarsen_graph(None, None, None, 60, equal_area=equal_area, salt=1, start=shared,
                          total_area=float(area.sum()))
    assert rand_index_error(other.groups, one.groups) > 0


def test_the_consensus_coarsenings_and_their_maps_of_the_shared_nodes():
    # coarsenings() continues the shared rounds from the shared nodes themselves: each
    # run must still be the one-call coarsening with its salt (groups bit for bit), its
    # map of the shared nodes composed with the shared map must be its groups, and the
    # medoid's comparison on the shared nodes (their areas summed) must be the one on
    # every fine node.
    from meshlab_spectral.core.consensus import area_rand_error, coarsenings
    v, f, a = sphere_graph()
    vol = np.asarray(a.sum(axis=1)).ravel()
    area = np.random.default_rng(3).uniform(0.5, 1.5, len(f))
    runs, on_shared = coarsenings(a, vol, area, 60, True, 3)
    shared = coarsen_graph(a, vol, area, target=60, equal_area=True, stop=480)
    maps, shared_area = on_shared
    assert np.allclose(shared_area, np.bincount(shared.groups, weights=area))
    for salt, (run, local) in enumerate(zip(runs, maps)):
        alone = coarsen_graph(None, None, None, 60, equal_area=True, salt=salt, start=shared,
                              total_area=float(area.sum()))
        assert np.array_equal(run.groups, alone.groups)
        assert (run.adjacency != alone.adjacency).nnz == 0
        assert np.array_equal(local[shared.groups], run.groups)
    lab = [np.arange(c.adjacency.shape[0]) % 4 for c in runs]
    fine = area_rand_error(lab[0][runs[0].groups], lab[1][runs[1].groups], area)
    assert fine > 0.01
    assert area_rand_error(lab[0][maps[0]], lab[1][maps[1]], shared_area) == pytest.approx(fine)
    assert coarsenings(a, vol, area, 60, True, 1)[1] is None


def test_area_rand_error_by_hand():
    from meshlab_spectral.core.consensus import area_rand_error
    # Areas 1, 1, 2 (fractions 1/4, 1/4, 1/2); a = {0,1}{2}, b = {0}{1,2}.
    # Together in a only: (0,1) drawn in either order, 2 * 1/4 * 1/4 = 1/8; together in b
    # only: (1,2), 2 * 1/4 * 1/2 = 1/4; total 3/8.
    a, b, w = np.array([0, 0, 1]), np.array([0, 1, 1]), np.array([1.0, 1.0, 2.0])
    assert area_rand_error(a, b, w) == pytest.approx(3 / 8)
    assert area_rand_error(a, a, w) == pytest.approx(0.0)


def test_medoid_is_the_hierarchy_the_others_agree_with():
    from meshlab_spectral.core.consensus import medoid

    class Levels:  # a hierarchy's labels(k): the first k-1 "cuts" of a label array
        def __init__(self, lab):
            self.lab, self.max_segments = np.asarray(lab), 3

        def labels(self, k):
            return np.minimum(self.lab, k - 1)

    near = [0, 0, 1, 1, 2, 2]
    hs = [Levels([0, 1, 1, 2, 2, 2]), Levels(near), Levels([0, 0, 1, 1, 1, 2]), Levels(near)]
    maps = [np.arange(6)] * 4
    assert medoid(hs, maps, np.ones(6)) == 1  # the first of the two that agree


def _cut(a, lab):
    coo = sp.coo_matrix(a)
    return coo.data[lab[coo.row] != lab[coo.col]].sum() / 2


def test_refine_counterexample_path_with_weights_1_5_1():
    # a-b-c-d, weights 1, 5, 1, labels 0 0 1 1: cut 5. Moving b and c together
    # (the old pass) swapped them and gave cut 7; one at a time gives cut 1.
    w = sp.csr_matrix((np.array([1.0, 5.0, 1.0] * 2),
                       (np.array([0, 1, 2, 1, 2, 3]), np.array([1, 2, 3, 0, 1, 2]))), shape=(4, 4))
    lab = np.array([0, 0, 1, 1])
    out = refine_boundaries(w, lab, rounds=1)
    assert _cut(w, out) == 1.0 and len(set(out)) == 2


def _sphere_with_random_weights(rng, n_around, low, high):
    """A UV sphere's dual graph with uniform random similarity weights in [low, high)."""
    v, f = synthetic.uv_sphere(1.0, 10, n_around)
    adj = dg.face_adjacency(f)
    return v, f, dg.similarity_matrix(adj, rng.uniform(low, high, adj.pairs.shape[0]), len(f))


@pytest.mark.parametrize("seed", range(5))
def test_refine_never_increases_the_cut_on_random_graphs(seed):
    rng = np.random.default_rng(seed)
    v, f, a = _sphere_with_random_weights(rng, 12, 0.01, 5.0)
    lab = rng.integers(0, 4, len(f))
    before = _cut(a, lab)
    for rounds in (1, 2, 5):
        after = _cut(a, refine_boundaries(a, lab, rounds=rounds))
        assert after <= before + 1e-12


def test_refine_never_increases_cut_and_merge_makes_segments_connected():
    v, f, a = sphere_graph()
    z = v[f].mean(axis=1)[:, 2]
    noisy = (z > 0).astype(int)
    rng = np.random.default_rng(2)
    flip = rng.random(len(f)) < 0.03
    noisy[flip] = 1 - noisy[flip]
    coo = sp.coo_matrix(a)
    cut = lambda lab: coo.data[lab[coo.row] != lab[coo.col]].sum()
    refined = refine_boundaries(a, noisy, rounds=5)
    assert cut(refined) < cut(noisy)
    merged = merge_fragments(a, refined, np.ones(len(f)))
    assert merged.max() == 1
    for k in range(2):
        idx = np.flatnonzero(merged == k)
        assert connected_components(a[idx][:, idx])[0] == 1
    truth = (z > 0).astype(int)
    assert rand_index_error(merged, truth) < 0.6 * rand_index_error(noisy, truth)


def test_large_mesh_path_agrees_with_direct_path(chain):
    v, f, necks = chain
    k1, k2 = principal_curvatures(v, f)
    # k = 5: the three balls and the two neck rings between their concave creases
    direct = mls.segment(v, f, k1, k2, n_segments=5, preset="default", coarsen=0)
    coarse = mls.segment(v, f, k1, k2, n_segments=5, preset="default", coarsen=1500,
                         coarsen_above=0)
    # The recursion really ran on aggregates: at most the target, mapped back to faces.
    assert direct.hierarchy.face_map is None
    n_nodes = coarse.hierarchy.nodes[0].faces.size
    assert n_nodes <= 1500 and coarse.hierarchy.face_map.shape == (len(f),)
    assert rand_index_error(direct.labels, coarse.labels) < 0.01
    assert (np.sort(np.bincount(coarse.labels)) > 2000).sum() == 3
    # the hierarchy of the coarse path still reads off coarser levels
    assert coarse.labels_at(2).max() == 1


def path_graph(weights):
    n = len(weights) + 1
    i = np.arange(n - 1)
    a = sp.coo_matrix((weights, (i, i + 1)), shape=(n, n))
    return sp.csr_matrix(a + a.T)


def test_merge_fragments_resolves_a_chain_longer_than_any_pass_cap():
    # A large part (node 0) and a chain of 60 one-node parts, each too small to
    # keep, with weights rising along the chain: every piece's strongest
    # neighbour is another small piece, so one merge happens per pass and 60
    # passes are needed (the old code stopped after 50 with several labels).
    m = 60
    a = path_graph(np.arange(1.0, m + 1.0))
    area = np.r_[1000.0, np.ones(m)]
    labels = np.arange(m + 1)
    merged = merge_fragments(a, labels, area, min_fraction=100.0 / area.sum())
    assert np.all(merged == 0)


def test_largest_piece_rule_leaves_both_sides_connected():
    from meshlab_spectral.core.bisection import _largest_piece_rule
    rng = np.random.default_rng(5)
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    a = dg.similarity_matrix(dg.face_adjacency(f), np.ones(dg.face_adjacency(f).pairs.shape[0]), len(f))
    area = rng.uniform(0.5, 1.5, len(f))
    upper = sp.triu(a, k=1).tocoo()
    edges = (upper.row, upper.col)
    centroid_z = v[f].mean(axis=1)[:, 2]
    masks = [rng.random(len(f)) < 0.5 for _ in range(20)] + [centroid_z < 0.3]
    for mask in masks:
        out = _largest_piece_rule(a, mask, area)
        # With the edge list (the fast check of connected sides) the same answer.
        assert np.array_equal(_largest_piece_rule(a, mask, area, edges=edges), out)
        for side in (True, False):
            idx = np.flatnonzero(out == side)
            assert idx.size > 0
            assert connected_components(a[idx][:, idx], directed=False)[0] == 1
    # Two connected sides (a cap and the rest) are kept as they are.
    assert np.array_equal(out, masks[-1])


def _refine_by_loops(a, labels, rounds):
    """The documented rule, face by face: the oracle of refine_boundaries."""
    a = sp.csr_matrix(a)
    lab = np.asarray(labels, np.int64).copy()
    n, k = lab.size, int(lab.max()) + 1
    for _ in range(rounds):
        want = {}
        for i in range(n):
            aff = {}
            for e in range(a.indptr[i], a.indptr[i + 1]):
                aff[lab[a.indices[e]]] = aff.get(lab[a.indices[e]], 0.0) + a.data[e]
            others = [(w, l) for l, w in aff.items() if l != lab[i]]
            if others:
                w, l = max(others)  # the largest weight; of equal ones the larger label
                if w - aff.get(lab[i], 0.0) > 0:
                    want[i] = (w - aff.get(lab[i], 0.0), l)
        if not want:
            break
        go = [i for i in want if not any(
            j in want and (want[j][0] > want[i][0] or (want[j][0] == want[i][0] and j < i))
            for j in a.indices[a.indptr[i]:a.indptr[i + 1]])]
        sizes = np.bincount(lab, minlength=k)
        leaving = np.bincount(lab[go], minlength=k) if go else np.zeros(k, np.int64)
        moved = [i for i in go if sizes[lab[i]] > leaving[lab[i]]]
        if not moved:
            break
        for i in moved:
            lab[i] = want[i][1]
    return lab


@pytest.mark.parametrize("seed", range(4))
def test_refine_boundaries_moves_exactly_the_faces_the_rule_says(seed):
    rng = np.random.default_rng(seed)
    v, f, a = _sphere_with_random_weights(rng, 14, 0.2, 1.0)
    z = v[f].mean(axis=1)[:, 2]
    labels = np.digitize(z + rng.normal(0, 0.15, z.size), [-0.3, 0.4])  # 3 noisy bands
    assert np.array_equal(refine_boundaries(a, labels, 3), _refine_by_loops(a, labels, 3))


def test_entry_rows_of_any_slice_are_the_full_row_array_sliced():
    from meshlab_spectral.core.chunks import entry_rows

    rng = np.random.default_rng(8)
    counts = rng.integers(0, 4, size=40)  # empty rows included
    counts[[0, 39]] = 0
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    full = np.repeat(np.arange(40), counts)
    for e0, e1 in [(0, full.size), (0, 0), (full.size, full.size), (3, 4)] + [
            tuple(sorted(rng.integers(0, full.size + 1, size=2))) for _ in range(50)]:
        assert np.array_equal(entry_rows(indptr, slice(e0, e1)), full[e0:e1])
    assert np.array_equal(entry_rows(indptr), full)
