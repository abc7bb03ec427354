import numpy as np
import pytest

from meshlab_spectral.core import dual_graph as dg
from meshlab_spectral.core import weights as wt
from meshlab_spectral.testing import synthetic


def brute_adjacency(faces):
    pairs = set()
    for i in range(len(faces)):
        for j in range(i + 1, len(faces)):
            if len(set(faces[i]) & set(faces[j])) == 2:
                pairs.add((i, j))
    return pairs


def test_face_adjacency_matches_brute_force_on_closed_mesh():
    v, f = synthetic.uv_sphere(1.0, 6, 8)
    adj = dg.face_adjacency(f)
    assert set(map(tuple, adj.pairs.tolist())) == brute_adjacency(f.tolist())
    assert adj.pairs.shape[0] == 3 * len(f) // 2
    assert adj.n_boundary_edges == 0 and adj.nonmanifold_edges.shape[0] == 0


def test_boundary_and_nonmanifold_edges_link_nothing():
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 1, 5]])
    adj = dg.face_adjacency(f)
    # edge 0-1 is shared by three faces: no links through it
    assert adj.nonmanifold_edges.tolist() == [[0, 1]]
    assert set(map(tuple, adj.pairs.tolist())) == {(0, 3)}
    assert adj.n_boundary_edges == 7


def test_paper_weights_band_rules():
    f = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2]])
    adj = dg.face_adjacency(f)
    si = np.array([0.3, 0.45, 0.9])
    both = wt.paper_weights(si, adj, rule="both")
    either = wt.paper_weights(si, adj, rule="either")
    lookup = {tuple(p): i for i, p in enumerate(adj.pairs.tolist())}
    assert both[lookup[(0, 1)]] == 0.1 and both[lookup[(1, 2)]] == 1.0
    assert either[lookup[(1, 2)]] == 0.1
    # band is half-open (0.25, 0.5]; NaN (flat) is never in it
    assert wt.in_band(np.array([0.25, 0.5, np.nan])).tolist() == [False, True, False]


def test_similarity_matrix_is_symmetric_with_zero_diagonal():
    v, f = synthetic.uv_sphere(1.0, 8, 10)
    adj = dg.face_adjacency(f)
    w = np.random.default_rng(0).uniform(0.1, 1, adj.pairs.shape[0])
    a = dg.similarity_matrix(adj, w, len(f))
    assert (a != a.T).nnz == 0
    assert np.all(a.diagonal() == 0)
    assert a.nnz == 2 * adj.pairs.shape[0]


def test_dihedral_sign_convex_and_concave():
    # Two faces folded upwards along the x axis (a valley) and downwards (a ridge).
    v_valley = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0.5], [0.5, -1, 0.5]], float)
    v_ridge = v_valley * [1, 1, -1]
    f = np.array([[0, 1, 2], [1, 0, 3]])
    adj = dg.face_adjacency(f)
    valley = dg.dihedral_angles(v_valley, f, adj)[0]
    ridge = dg.dihedral_angles(v_ridge, f, adj)[0]
    assert valley < 0 < ridge
    assert abs(valley) == pytest.approx(abs(ridge))


def _folded_strip(n=4, m=5, width=2.0):
    """A flat 2 x width strip folded 90 degrees along x = 1 (the fold line is
    ``width`` long, and no triangle has two edges on it)."""
    x = np.linspace(0.0, 2.0, 2 * n + 1)
    y = np.linspace(0.0, width, m + 1)
    xx, yy = (g.ravel() for g in np.meshgrid(x, y, indexing="ij"))
    up = xx > 1.0
    v = np.stack([np.where(up, 1.0, xx), yy, np.where(up, xx - 1.0, 0.0)], 1)
    idx = np.arange(xx.size).reshape(2 * n + 1, m + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def test_sharp_creases_keep_only_lines_at_least_min_length_long():
    v, f = _folded_strip(width=2.0)
    links = dg.manifold_links(v, dg.face_adjacency(f))
    c = v[f].mean(axis=1)
    on_fold = (c[links.pairs[:, 0], 0] < 1.0) != (c[links.pairs[:, 1], 0] < 1.0)
    assert on_fold.sum() == 5                       # m = 5 edges along the fold
    every = wt.sharp_creases(v, f, links, np.radians(45.0))
    np.testing.assert_array_equal(every, on_fold)
    # The fold is one line of length 2.0 (hand-computed: the strip's width).
    np.testing.assert_array_equal(wt.sharp_creases(v, f, links, np.radians(45.0), min_length=1.99), on_fold)
    assert not wt.sharp_creases(v, f, links, np.radians(45.0), min_length=2.01).any()
    # A 90-degree fold is not sharp at 95 degrees.
    assert not wt.sharp_creases(v, f, links, np.radians(95.0)).any()


@pytest.mark.parametrize("n", [1, 2, 6])
def test_sharp_lines_of_a_box_are_its_twelve_edges_joined_at_the_corners(n):
    v, f = synthetic.box((1.0, 2.0, 3.0), n=n)
    links = dg.manifold_links(v, dg.face_adjacency(f))
    nrm = dg.face_normals(v, f)
    across = (nrm[links.pairs[:, 0]] * nrm[links.pairs[:, 1]]).sum(axis=1) < 0.5
    assert across.sum() == 12 * n
    # Every link across an edge of the box is sharp, even at the corners, where a
    # triangle has two sharp edges (the other bends 0), and nothing else is.
    sharp = wt.sharp_creases(v, f, links, np.radians(45.0))
    np.testing.assert_array_equal(sharp, across)
    # One network: 4 * (1 + 2 + 3) = 24 long.
    np.testing.assert_array_equal(wt.sharp_creases(v, f, links, np.radians(45.0), min_length=23.99), across)
    assert not wt.sharp_creases(v, f, links, np.radians(45.0), min_length=24.01).any()


def test_a_coarse_curve_is_not_a_sharp_crease():
    # A coarsely sampled sphere: some edges bend more than 25 degrees, but each
    # has a neighbour bent less than that and more than a third as much.
    v, f = synthetic.uv_sphere(1.0, 6, 12)
    links = dg.manifold_links(v, dg.face_adjacency(f))
    theta = np.degrees(np.abs(dg.dihedral_angles(v, f, links)))
    assert (theta > 25.0).sum() > 20 and theta.max() < 45.0
    assert not wt.sharp_creases(v, f, links, np.radians(25.0)).any()
    assert not wt.sharp_creases(v, f, links, np.radians(45.0)).any()


def test_nearest_face_of_another_component_matches_brute_force():
    # The linking of components asks, for every face, the nearest centroid in another
    # component; checked against all pairs, including faces whose 128 nearest are their own
    # component's (the per-component fallback) and many small components.
    from meshlab_spectral.core.dual_graph import _cross_component_nearest

    rng = np.random.default_rng(3)
    cases = []
    big = rng.normal(size=(1500, 3)) * 0.1  # one dense cluster far from two small ones
    cases.append((np.vstack([big, rng.normal(size=(6, 3)) + 5, rng.normal(size=(4, 3)) - 5]),
                  np.r_[np.zeros(1500, int), np.ones(6, int), np.full(4, 2)]))
    pts = rng.uniform(size=(900, 3))
    cases.append((pts, rng.integers(0, 45, size=900)))
    for centers, comp in cases:
        n_comp = int(comp.max()) + 1
        full = np.linalg.norm(centers[:, None] - centers[None], axis=2)
        full[comp[:, None] == comp[None]] = np.inf
        truth = full.min(axis=1)
        for reach, exact in ((np.inf, None), (0.05, comp > 0), (0.05, None)):
            d, j = _cross_component_nearest(centers, comp, n_comp, reach=reach, exact=exact)
            want = (truth <= reach) | (False if exact is None else exact)
            assert np.array_equal(j >= 0, want), reach
            assert np.allclose(d[want], truth[want]) and np.all(np.isinf(d[~want]))
            assert np.all(comp[j[want]] != comp[want])
            assert np.allclose(np.linalg.norm(centers[want] - centers[j[want]], axis=1), d[want])


def test_band_strength_ramp_by_hand():
    # Geometric mean of the two faces' curvedness x the average radius, on a ramp.
    curv = np.array([1.0, 4.0, 0.25, 4.0])
    pairs = np.array([[0, 1], [1, 3], [2, 0]])
    # pair (0, 1): sqrt(1 * 4) * 0.5 = 1.0 -> (1.0 - 0.5) / (1.5 - 0.5) = 0.5
    # pair (1, 3): 4 * 0.5 = 2.0 -> above 1.5: 1;  pair (2, 0): 0.5 * 0.5 = 0.25 -> 0
    got = wt.band_strength(curv, pairs, 0.5, (0.5, 1.5))
    assert np.allclose(got, [0.5, 1.0, 0.0])


def test_paper_weights_with_strength():
    f = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2]])
    adj = dg.face_adjacency(f)
    si = np.array([0.3, 0.45, 0.9])
    lookup = {tuple(p): i for i, p in enumerate(adj.pairs.tolist())}
    strength = np.full(adj.pairs.shape[0], 0.5)
    w = wt.paper_weights(si, adj, rule="both", strength=strength)
    # in the band: 0.1 ** 0.5; out of it: 1 whatever the strength
    assert np.isclose(w[lookup[(0, 1)]], np.sqrt(0.1)) and w[lookup[(1, 2)]] == 1.0
    full = wt.paper_weights(si, adj, rule="both", strength=np.ones(adj.pairs.shape[0]))
    assert np.array_equal(full, wt.paper_weights(si, adj, rule="both"))


def _surface_weights(**options):
    from meshlab_spectral.core import presets, stages
    from meshlab_spectral.core.geometry import mesh_geometry
    from meshlab_spectral.core.repair import prepare_mesh

    v0, f0, _ = synthetic.sphere_chain(2, n_rings=60, n_around=24)
    prep = prepare_mesh(v0, f0, "chain")
    params = presets.resolve_options("surface", options)
    v = prep.vertices * prep.scale
    zero = np.zeros(len(v0))
    geometry = mesh_geometry(v, prep.faces, prep.adjacency, prep.areas, params, prep.n_components)
    sig = stages.face_signals(v, prep.faces, prep.adjacency, prep.areas, prep.scale, zero, zero,
                              params, geometry.scale)
    weights, lengths, cell, by_area = stages.link_weights(v, prep.faces, prep.areas, geometry,
                                                          sig, params)
    return stages.similarity_graph(geometry.links.pairs, weights, lengths, prep.areas, cell,
                                   by_area).adjacency


def test_band_curvedness_reaches_the_weights():
    # The neck of two joined spheres is a saddle in the band: its pairs get 0.1.
    plain = _surface_weights()
    off = _surface_weights(band_rule="none")
    assert (plain != off).nnz > 0
    # A ramp no pair reaches: as if the band were off; one every pair passes: the band in full.
    assert abs(_surface_weights(band_curvedness=(1e3, 2e3)) - off).max() == 0
    assert abs(_surface_weights(band_curvedness=(0.0, 1e-9)) - plain).max() == 0


def test_nearest_face_of_another_component_asks_a_bounded_number_of_neighbours(monkeypatch):
    # A finely meshed component beside another (a model and its scaled copy): every
    # face's nearest few hundred are its own and within reach. Asking one tree for ever
    # more neighbours held k x faces indices (3.4 GB for 300k faces); now no query asks
    # for more than 64 per face, and the answer still matches all pairs.
    import scipy.spatial

    from meshlab_spectral.core.dual_graph import _cross_component_nearest

    asked = []

    class Recording(scipy.spatial.cKDTree):
        def query(self, x, k=1, **kw):
            asked.append(k)
            return super().query(x, k=k, **kw)

    monkeypatch.setattr(scipy.spatial, "cKDTree", Recording)
    g = np.linspace(0, 1, 40)
    dense = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)  # 1600 points, 0.026 apart
    centers = np.vstack([dense, dense * 0.3 + [1.2, 0, 0]])
    comp = np.r_[np.zeros(1600, int), np.ones(1600, int)]
    d, j = _cross_component_nearest(centers, comp, 2, reach=0.5)
    assert max(asked) <= 64
    full = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    full[comp[:, None] == comp[None]] = np.inf
    truth = full.min(axis=1)
    want = truth <= 0.5
    assert want.sum() > 1000 and np.array_equal(j >= 0, want)
    assert np.allclose(d[want], truth[want])


def test_nearest_other_component_keeps_the_nearest_of_several_in_reach():
    # Three dense parallel sheets (their 16 nearest are their own): a face of the
    # middle one has both others in reach, at 0.02 and 0.04; the nearer one must win
    # whatever order the components are visited in. Brute-force oracle.
    from meshlab_spectral.core.dual_graph import _cross_component_nearest

    g = np.linspace(0, 0.06, 30)  # 0.002 apart
    sheet = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)
    for order in ((0, 1, 2), (2, 1, 0)):
        heights = dict(zip(order, (0.0, 0.02, -0.04)))
        centers = np.vstack([sheet + [0, 0, heights[c]] for c in range(3)])
        comp = np.repeat(np.arange(3), len(sheet))
        d, j = _cross_component_nearest(centers, comp, 3, reach=0.05)
        full = np.linalg.norm(centers[:, None] - centers[None], axis=2)
        full[comp[:, None] == comp[None]] = np.inf
        truth = full.min(axis=1)
        assert np.array_equal(j >= 0, truth <= 0.05)
        assert np.allclose(d[j >= 0], truth[j >= 0])
        middle = comp == order[0]
        assert np.allclose(d[middle], 0.02)


def test_nearest_other_component_at_any_distance_for_a_finely_meshed_speck():
    # A dense patch (1600 faces, its 16 nearest are its own) far beyond the reach of
    # two sheets: every face of it that must be linked at any distance (a speck's
    # faces) gets its true nearest outside face; the others only within reach.
    from meshlab_spectral.core.dual_graph import _cross_component_nearest

    g = np.linspace(0, 0.1, 40)
    patch = np.stack(np.meshgrid(g, g, [0.0]), -1).reshape(-1, 3)
    rng = np.random.default_rng(5)
    centers = np.vstack([patch + [0.3, 0.2, 0.5], rng.uniform(size=(500, 3)) * [1, 1, 0.01],
                         rng.uniform(size=(300, 3)) * [1, 0.01, 1] + [0, 1.5, 0]])
    comp = np.r_[np.zeros(1600, int), np.ones(500, int), np.full(300, 2)]
    full = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    full[comp[:, None] == comp[None]] = np.inf
    truth = full.min(axis=1)
    d, j = _cross_component_nearest(centers, comp, 3, reach=0.01, exact=comp == 0)
    assert np.all(j[comp == 0] >= 0) and np.allclose(d[comp == 0], truth[comp == 0])
    assert truth[comp == 0].min() > 0.4  # far beyond the reach
    assert np.all(comp[j[comp == 0]] != 0)
    rest = comp != 0
    assert np.array_equal(j[rest] >= 0, truth[rest] <= 0.01)


@pytest.mark.parametrize("repeat", [False, True])
def test_matrices_sharing_one_pattern_equal_one_conversion_each(repeat):
    # The graph's weights and lengths from one conversion (stages._same_pattern) against
    # a similarity_matrix of each: the same pattern and values; with a repeated pair
    # (weights added up) as well.
    from meshlab_spectral.core import stages

    v, f = synthetic.uv_sphere(1.0, 6, 8)
    links = dg.manifold_links(v, dg.face_adjacency(f))
    if repeat:
        links = dg.FaceLinks(pairs=np.vstack([links.pairs, links.pairs[:3]]),
                             lengths=np.append(links.lengths, links.lengths[:3]),
                             kind=np.append(links.kind, links.kind[:3]),
                             edges=np.vstack([links.edges, links.edges[:3]]))
    rng = np.random.default_rng(2)
    weights = [rng.uniform(size=links.pairs.shape[0]), rng.uniform(size=links.pairs.shape[0])]
    got = stages._same_pattern(links, weights, f.shape[0])
    for m, w in zip(got, weights):
        one = dg.similarity_matrix(links, w, f.shape[0])
        assert np.array_equal(m.indptr, one.indptr) and np.array_equal(m.indices, one.indices)
        assert np.array_equal(m.data, one.data)
    assert np.shares_memory(got[0].indices, got[1].indices) != repeat
