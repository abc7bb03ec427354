import numpy as np
import pytest

from meshlab_spectral.core import dual_graph as dg
from meshlab_spectral.core import synthetic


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
    both = dg.paper_weights(si, adj, rule="both")
    either = dg.paper_weights(si, adj, rule="either")
    lookup = {tuple(p): i for i, p in enumerate(adj.pairs.tolist())}
    assert both[lookup[(0, 1)]] == 0.1 and both[lookup[(1, 2)]] == 1.0
    assert either[lookup[(1, 2)]] == 0.1
    # band is half-open (0.25, 0.5]; NaN (flat) is never in it
    assert dg.in_band(np.array([0.25, 0.5, np.nan])).tolist() == [False, True, False]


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
