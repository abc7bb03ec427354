import itertools

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

from meshlab_spectral.core import dual_graph as dg
from meshlab_spectral.testing import synthetic
from meshlab_spectral.core.cheeger import cheeger_ratio, cheeger_sweep, sweep_graph
from meshlab_spectral.core.spectral import fiedler_vector, normalize_rows, spectral_embedding


def random_graph(n, p, seed):
    rng = np.random.default_rng(seed)
    while True:
        upper = np.triu(rng.random((n, n)) < p, 1)
        w = np.triu(rng.uniform(0.1, 1.0, (n, n)), 1) * upper
        a = sp.csr_matrix(w + w.T)
        from scipy.sparse.csgraph import connected_components
        if connected_components(a)[0] == 1:
            return a


def mesh_graph(n_rings=20, n_around=24):
    v, f = synthetic.uv_sphere(1.0, n_rings, n_around)
    adj = dg.face_adjacency(f)
    return dg.similarity_matrix(adj, np.ones(adj.pairs.shape[0]), len(f))


@pytest.mark.parametrize("seed", range(5))
def test_sweep_equals_brute_force_over_thresholds(seed):
    a = random_graph(9, 0.4, seed)
    y = np.random.default_rng(seed).normal(size=9)
    res = cheeger_sweep(a, y)
    order = np.argsort(y, kind="stable")
    best = min(cheeger_ratio(a, np.isin(np.arange(9), order[:t])) for t in range(1, 9))
    assert res.ratio == pytest.approx(best)
    assert cheeger_ratio(a, res.mask) == pytest.approx(res.ratio)


def test_sweep_cut_is_optimal_among_all_subsets_on_two_cliques():
    # Two 4-cliques joined by one light edge: the optimum over all 2^n subsets
    # is the bridge, and the Fiedler sweep finds it.
    w = np.zeros((8, 8))
    w[:4, :4] = 1
    w[4:, 4:] = 1
    np.fill_diagonal(w, 0)
    w[3, 4] = w[4, 3] = 0.05
    a = sp.csr_matrix(w)
    brute = min(cheeger_ratio(a, np.array(m, bool))
                for m in itertools.product([0, 1], repeat=8) if 0 < sum(m) < 8)
    y, _, _ = fiedler_vector(a)
    res = cheeger_sweep(a, y)
    assert res.ratio == pytest.approx(brute)
    assert sorted(np.flatnonzero(res.mask).tolist()) in ([0, 1, 2, 3], [4, 5, 6, 7])


def test_sweep_with_area_volume_and_min_side():
    a = random_graph(12, 0.5, 7)
    y = np.arange(12.0)
    vol = np.linspace(1, 2, 12)
    res = cheeger_sweep(a, y, volume=vol, min_side=3)
    assert 3 <= res.mask.sum() <= 9
    assert cheeger_ratio(a, res.mask, vol) == pytest.approx(res.ratio)


@pytest.mark.parametrize("seed", range(3))
def test_a_prepared_sweep_graph_counts_each_edge_once_with_its_volume(seed):
    # Oracle: the ratio of the returned set recomputed from the matrix, and the brute
    # force over thresholds, with a non-degree volume given once to the graph.
    a = random_graph(10, 0.4, seed)
    rng = np.random.default_rng(seed)
    y, vol = rng.normal(size=10), rng.uniform(0.5, 2.0, 10)
    graph = sweep_graph(a, vol)
    assert graph.row.size == a.nnz // 2 and np.all(graph.row < graph.col)
    res = cheeger_sweep(graph, y)
    order = np.argsort(y, kind="stable")
    best = min(cheeger_ratio(a, np.isin(np.arange(10), order[:t]), vol) for t in range(1, 10))
    assert res.ratio == pytest.approx(best)
    assert cheeger_ratio(a, res.mask, vol) == pytest.approx(res.ratio)
    with pytest.raises(ValueError, match="10 nodes, y has 9"):
        cheeger_sweep(graph, y[:9])
    with pytest.raises(ValueError, match="has its volumes already"):
        cheeger_sweep(graph, y, volume=vol)


@pytest.mark.parametrize("solver", ["dense", "eigsh", "lobpcg"])
def test_embedding_solves_generalized_problem(solver):
    a = mesh_graph(24, 30)  # 1440 faces
    n = a.shape[0]
    vals, u = spectral_embedding(a, 3, solver=solver, seed=0)
    d = np.asarray(a.sum(axis=1)).ravel()
    lap = sp.diags(d) - a
    ref = scipy.linalg.eigh(lap.toarray(), np.diag(d), eigvals_only=True, subset_by_index=[0, 2])
    assert np.allclose(vals, ref, atol=1e-5)
    resid = lap @ u - (sp.diags(d) @ u) * vals
    assert np.abs(resid).max() < 1e-3
    assert np.allclose(u[:, 0], u[0, 0])  # first vector is constant


@pytest.mark.parametrize("solver", ["dense", "eigsh"])
@pytest.mark.parametrize("with_mass", [False, True])
def test_embedding_solves_the_problem_with_uneven_degrees_and_masses(solver, with_mass):
    # Random weights (degrees differ from node to node, so a wrongly scaled Laplacian
    # shows) and a random mass; oracle: LAPACK's generalized solver on L u = lambda M u.
    rng = np.random.default_rng(1)
    v, f = synthetic.uv_sphere(1.0, 14, 18)
    adj = dg.face_adjacency(f)
    a = dg.similarity_matrix(adj, rng.uniform(0.1, 2.0, adj.pairs.shape[0]), len(f))
    n = a.shape[0]
    d = np.asarray(a.sum(axis=1)).ravel()
    mass = rng.uniform(0.5, 2.0, n) if with_mass else None
    m = d if mass is None else mass * (d.sum() / mass.sum())
    vals, u = spectral_embedding(a, 3, solver=solver, seed=0, mass=mass)
    lap = (sp.diags(d) - a).toarray()
    ref = scipy.linalg.eigh(lap, np.diag(m), eigvals_only=True, subset_by_index=[0, 2])
    assert np.allclose(vals, ref, atol=1e-8)
    assert np.abs(lap @ u - (m[:, None] * u) * vals).max() < 1e-6


def test_embedding_is_deterministic_bit_for_bit():
    a = mesh_graph(30, 40)
    _, u1 = spectral_embedding(a, 3, solver="eigsh", seed=3)
    _, u2 = spectral_embedding(a, 3, solver="eigsh", seed=3)
    assert np.array_equal(u1, u2)


def test_normalize_rows():
    x = normalize_rows(np.array([[3.0, 4.0], [0.0, 0.0]]))
    assert np.allclose(x, [[0.6, 0.8], [0, 0]])


def test_isolated_node_is_rejected():
    a = sp.csr_matrix(np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]], float))
    with pytest.raises(ValueError, match="isolated"):
        spectral_embedding(a, 2)


def test_arpack_non_convergence_solves_again_and_warns(monkeypatch):
    import scipy.sparse.linalg as spla

    from meshlab_spectral.core import spectral

    a = mesh_graph(24, 30)  # 1440 nodes: the eigsh path
    ref_vals, ref_u = spectral_embedding(a, 3, solver="dense")

    def no_convergence(*args, **kwargs):
        raise spla.ArpackNoConvergence("no", np.zeros(1), np.zeros((a.shape[0], 1)))

    monkeypatch.setattr(spectral.spla, "eigsh", no_convergence)
    with pytest.warns(RuntimeWarning, match="ARPACK did not converge.*LAPACK"):
        vals, u = spectral_embedding(a, 3, solver="eigsh")
    assert np.allclose(vals, ref_vals) and np.allclose(np.abs(u), np.abs(ref_u), atol=1e-8)


def test_lobpcg_without_pyamg_uses_a_diagonal_preconditioner(monkeypatch):
    from meshlab_spectral.core import spectral

    a = mesh_graph(24, 30)
    monkeypatch.setattr(spectral, "_have_pyamg", lambda: False)
    vals, _ = spectral_embedding(a, 3, solver="lobpcg")
    ref, _ = spectral_embedding(a, 3, solver="dense")
    assert np.allclose(vals, ref, atol=1e-5)


def test_sweep_directions_are_fixed_unit_vectors_that_cover_the_embedding():
    from meshlab_spectral.core.bisection import sweep_directions

    d = sweep_directions(24, 3)
    assert d.shape == (24, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.array_equal(d, sweep_directions(24, 3))  # the same on every call
    # Directions cover the sphere: every axis has a direction within 45 degrees.
    for axis in np.eye(3):
        assert np.max(np.abs(d @ axis)) > np.cos(np.radians(45))


def test_a_direction_between_two_turned_eigenvectors_finds_the_cut_neither_axis_gives():
    # Two columns that mix two appendages (as eigenvectors of nearly equal eigenvalues
    # do): nodes 4-5 and 6-7 hang off a clique; column 1 is high on both appendages,
    # column 2 tells them apart but orders the clique's nodes among them. Along the axes
    # the best cut takes both or a mixture; a direction in between puts one appendage
    # alone at the top.
    from meshlab_spectral.core.bisection import sweep_directions

    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (0, 4), (4, 5), (0, 6), (6, 7)]
    a = sp.coo_matrix((np.ones(len(edges)), tuple(np.array(edges).T)), shape=(8, 8)).tocsr()
    a = (a + a.T).tocsr()
    c1 = np.array([-1, -1, -1, -1, 1, 2, 1, 2.0])
    c2 = np.array([-0.5, -0.4, 0.4, 0.5, 0.3, 0.3, -0.3, -0.3])
    emb = np.stack([c1, c2], axis=1)
    axes = [cheeger_sweep(a, emb[:, j], balance=0.5).ratio for j in range(2)]
    turned = [cheeger_sweep(a, emb @ u, balance=0.5) for u in sweep_directions(24, 2)]
    best = min(turned, key=lambda s: s.ratio)
    assert best.ratio < min(axes)
    side = best.mask if best.mask.sum() <= 4 else ~best.mask
    assert set(np.flatnonzero(side)) in ({4, 5}, {6, 7})


def test_best_cut_sweeps_the_directions_it_is_given(monkeypatch):
    # Every direction's combination of the embedding's columns is swept, besides the columns.
    import meshlab_spectral.core.bisection as bisection
    from meshlab_spectral.core.bisection import sweep_directions

    rng = np.random.default_rng(0)
    emb = np.column_stack([np.ones(8), rng.normal(size=(8, 2))])
    monkeypatch.setattr(bisection, "spectral_embedding", lambda *a, **k: (np.zeros(3), emb))
    swept = []
    real = bisection.cheeger_sweep

    def spy(adjacency, y, **kw):
        swept.append(np.asarray(y).copy())
        return real(adjacency, y, **kw)

    monkeypatch.setattr(bisection, "cheeger_sweep", spy)
    a = sp.csr_matrix(np.ones((8, 8)) - np.eye(8))
    bisection.best_cut(a, n_vectors=3, multi_sweep=True, normalize=False, directions=5)
    expected = [emb[:, 1], emb[:, 2]] + [emb[:, 1:] @ u for u in sweep_directions(5, 2)]
    assert len(swept) == len(expected)
    assert all(np.allclose(y, e) for y, e in zip(swept, expected))


@pytest.mark.parametrize("seed", range(4))
def test_sweep_keeps_the_smallest_part_in_node_sizes_not_node_counts(seed):
    # Nodes of unequal size (faces per aggregate, or area): a threshold is allowed
    # only when both sides weigh at least min_size. Oracle: every threshold by hand.
    rng = np.random.default_rng(seed)
    a = random_graph(10, 0.5, seed)
    y = rng.normal(size=10)
    size = rng.uniform(0.05, 2.0, 10)
    min_size = 0.3 * size.sum()
    res = cheeger_sweep(a, y, size=size, min_size=min_size)
    order = np.argsort(y, kind="stable")
    allowed = []
    for t in range(1, 10):
        mask = np.isin(np.arange(10), order[:t])
        if min(size[mask].sum(), size[~mask].sum()) >= min_size:
            allowed.append(cheeger_ratio(a, mask))
    assert allowed, "the oracle needs at least one allowed threshold"
    assert res.ratio == pytest.approx(min(allowed))
    assert min(size[res.mask].sum(), size[~res.mask].sum()) >= min_size


def test_a_light_node_behind_a_weak_edge_is_not_a_part_however_many_nodes_it_has():
    # A path whose first node hangs on by a weak edge (a speck behind a sharp
    # crease) and weighs 0.1 (a finely meshed, tiny area): one node passes any
    # node-count floor, its size does not.
    n = 10
    w = np.zeros((n, n))
    for i in range(n - 1):
        w[i, i + 1] = w[i + 1, i] = 0.01 if i == 0 else 1.0
    a = sp.csr_matrix(w)
    size = np.ones(n)
    size[0] = 0.1
    y = np.arange(n, dtype=float)
    # Area volumes and a balance that favours small pieces (as forced cuts use).
    free = cheeger_sweep(a, y, volume=size, balance=0.2)
    assert free.mask.sum() in (1, n - 1)  # without sizes: the speck
    res = cheeger_sweep(a, y, volume=size, balance=0.2, size=size, min_size=1.0)
    assert min(size[res.mask].sum(), size[~res.mask].sum()) >= 1.0


def test_first_valid_takes_the_next_cut_when_connecting_the_sides_leaves_one_too_small():
    from meshlab_spectral.core.bisection import first_valid
    from meshlab_spectral.core.cheeger import SweepCut

    size = np.ones(6)

    def cut(nodes, ratio):
        mask = np.isin(np.arange(6), nodes)
        return SweepCut(mask=mask, ratio=ratio, cut=1.0, volume=(1.0, 1.0), threshold=0.0), ratio

    # The preferred cut has 2 nodes on its side, but one of them is a piece that the
    # connectivity rule moves over (here: node 5 always goes to the other side).
    def connect(mask):
        out = mask.copy()
        out[5] = False
        return out

    best, second = cut([4, 5], 0.1), cut([0, 1, 2], 0.2)
    sweep, y, mask = first_valid([best, second], connect, size, min_size=2.0)
    assert y == 0.2 and mask.tolist() == [True, True, True, False, False, False]
    # Without a size floor the preferred cut stays, made connected.
    sweep, y, mask = first_valid([best, second], connect, None, 0.0)
    assert y == 0.1 and mask.sum() == 1
    # When no cut keeps the floor, the preferred one (the caller then rejects it).
    sweep, y, mask = first_valid([best], connect, size, min_size=2.0)
    assert y == 0.1
