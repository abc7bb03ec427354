import numpy as np
import pytest

from meshlab_spectral.core import shape_index as shp
from meshlab_spectral.testing import synthetic
from meshlab_spectral.meshlab.curvature import principal_curvatures


def test_sort_principal_curvatures_orders_elementwise():
    k1, k2 = shp.sort_principal_curvatures([1.0, -2.0, 3.0], [2.0, -1.0, 3.0])
    assert np.array_equal(k1, [2.0, -1.0, 3.0])
    assert np.array_equal(k2, [1.0, -2.0, 3.0])


@pytest.mark.parametrize("k1,k2,expected", [
    (1.0, 1.0, 1.0),      # convex spherical cap
    (1.0, 0.0, 0.75),     # convex cylinder (ridge)
    (1.0, -1.0, 0.5),     # symmetric saddle
    (0.0, -1.0, 0.25),    # concave cylinder (rut)
    (-1.0, -1.0, 0.0),    # concave cup
])
def test_shape_index_on_analytic_values(k1, k2, expected):
    assert shp.shape_index([k1], [k2])[0] == pytest.approx(expected, abs=1e-12)


def test_shape_index_matches_pymeshlab_own_shape_index_output():
    # Oracle: pymeshlab's "Shape Index" colour output s (in [-1, 1]) for the same
    # curvatures; the paper's scale is (1 + s) / 2 (module doc).
    import pymeshlab

    v, f, _ = synthetic.torus(3.0, 1.0, 48, 24)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
    got = {}
    for which in ("Min Curvature", "Max Curvature", "Shape Index"):
        ms.compute_curvature_principal_directions_per_vertex(
            method="Taubin approximation", curvcolormethod=which, autoclean=False)
        got[which] = ms.current_mesh().vertex_scalar_array().copy()
    k1, k2 = shp.sort_principal_curvatures(got["Min Curvature"], got["Max Curvature"])
    assert np.allclose(shp.shape_index(k1, k2), (1 + got["Shape Index"]) / 2, atol=1e-6)


def test_hyperbolic_band_is_concave_saddle():
    # Dominant negative curvature (where parts meet) is in (0.25, 0.5].
    assert 0.25 < shp.shape_index([0.3], [-1.0])[0] <= 0.5
    # Dominant positive curvature (a thin convex neck) is not.
    assert shp.shape_index([1.0], [-0.3])[0] > 0.5


def test_curvedness_and_flat_rule():
    c = shp.curvedness([3.0, 0.0], [4.0, 0.0])
    assert c[0] == pytest.approx(np.sqrt(12.5))
    flat = shp.flat_faces(np.array([0.01, 1.0]), scale=1.0, threshold=0.05)
    assert flat.tolist() == [True, False]


def test_mesh_scale_of_sphere_is_its_radius():
    v, f = synthetic.uv_sphere(2.5, 48, 64)
    assert shp.mesh_scale(v, f) == pytest.approx(2.5, rel=3e-3)  # centroids lie inside


def test_pymeshlab_sphere_shape_index_is_convex_cap():
    v, f = synthetic.uv_sphere(2.0, 40, 60)
    k1, k2 = principal_curvatures(v, f)
    assert np.median(k1) == pytest.approx(0.5, rel=0.03)
    assert np.median(k2) == pytest.approx(0.5, rel=0.03)
    assert np.all(k1 >= k2)
    assert np.quantile(shp.shape_index(k1, k2), 0.05) > 0.97


def test_pymeshlab_torus_shape_index_matches_analytic():
    v, f, ang = synthetic.torus(3.0, 1.0, 96, 48)
    k1, k2 = principal_curvatures(v, f)
    t1, t2 = synthetic.torus_curvatures(ang, 3.0, 1.0)
    assert np.abs(k2 - t2).mean() < 0.01
    assert np.abs(k1 - t1).mean() < 0.03
    si, ref = shp.shape_index(k1, k2), shp.shape_index(t1, t2)
    assert np.abs(si - ref).max() < 0.02
    # inner equator: k1 = 1, k2 = -1/2 -> a saddle, outer: a convex bump
    inner = np.abs(np.cos(ang[:, 1]) + 1) < 1e-9
    assert si[inner].mean() == pytest.approx(0.5 + np.arctan2(0.5, 1.5) / np.pi, abs=0.01)


def test_pymeshlab_cylinder_profile_shape_index():
    # A long capsule: the straight middle is a convex cylinder, SI = 0.75.
    r = lambda z: np.sqrt(np.maximum(1 - np.maximum(np.abs(z) - 2, 0) ** 2, 0))
    v, f = synthetic.revolution_mesh(r, -3, 3, 160, 64)
    k1, k2 = principal_curvatures(v, f)
    si = shp.shape_index(k1, k2)
    mid = np.abs(v[:, 2]) < 1.5
    assert np.median(si[mid]) == pytest.approx(0.75, abs=0.02)


def test_pymeshlab_saddle_center():
    v, f = synthetic.saddle_patch(41)
    k1, k2 = principal_curvatures(v, f)
    c = len(v) // 2
    assert k1[c] == pytest.approx(2.0, rel=0.02) and k2[c] == pytest.approx(-2.0, rel=0.02)
    assert shp.shape_index(k1, k2)[c] == pytest.approx(0.5, abs=1e-3)


def test_corner_mean_is_numpys_mean_over_the_corners_bit_for_bit():
    from meshlab_spectral.core.shape_index import corner_mean
    rng = np.random.default_rng(5)
    f = rng.integers(0, 50, size=(200, 3)).astype(np.int32)
    for values in (rng.normal(size=50) * 1e3, rng.normal(size=(50, 3))):
        assert np.array_equal(corner_mean(values, f), values[f].mean(axis=1))


def _shuffled_torus(seed=5):
    # Vertices and faces in random order, so every slab's piece has faces crossing in
    # from the others all along its border.
    v, f, _ = synthetic.torus(3.0, 1.0, 40, 20)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(v.shape[0])
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(perm.size)
    return v[perm], inverse[f][rng.permutation(f.shape[0])]


def test_discrete_curvature_in_pieces_equals_the_whole_mesh_bit_for_bit(monkeypatch):
    from meshlab_spectral.meshlab import curvature

    v, f = _shuffled_torus()
    whole = principal_curvatures(v, f)
    calls = []
    real = curvature._filter_values
    monkeypatch.setattr(curvature, "_filter_values",
                        lambda *a: calls.append(a[2].shape[0]) or real(*a))
    monkeypatch.setattr(curvature, "PIECE_FACES", 200)
    pieces = principal_curvatures(v, f)
    assert len(calls) == -(-f.shape[0] // 200) and max(calls) < f.shape[0]
    assert np.array_equal(pieces[0], whole[0]) and np.array_equal(pieces[1], whole[1])
    # The values are the torus's, not zeros: the outer equator's k1 is 1 / minor radius.
    assert np.percentile(whole[0], 90) > 0.8


def test_a_mesh_refused_in_pieces_goes_through_the_whole_mesh_repair(monkeypatch):
    # A fin on one edge makes it non-manifold: the filter refuses the piece holding it,
    # and the curvature is the whole mesh's, computed on the split copy as before.
    from meshlab_spectral.meshlab import curvature

    v, f = _shuffled_torus()
    a, b = f[0, 0], f[0, 1]
    v = np.vstack([v, v[a] + [0.0, 0.0, 0.5]])
    f = np.vstack([f, [[a, b, v.shape[0] - 1]]])
    whole = principal_curvatures(v, f)
    monkeypatch.setattr(curvature, "PIECE_FACES", 200)
    pieces = principal_curvatures(v, f)
    assert np.array_equal(pieces[0], whole[0]) and np.array_equal(pieces[1], whole[1])


def test_a_slab_without_vertices_is_skipped(monkeypatch):
    # Vertices sharing one coordinate can leave a slab empty: its piece has no faces
    # (pymeshlab refuses an empty mesh), and the others still give the whole mesh's values.
    from meshlab_spectral.core import chunks
    from meshlab_spectral.meshlab import curvature

    v, f = _shuffled_torus()
    whole = principal_curvatures(v, f)
    real = chunks.slab_ids
    # Three pieces (1600 faces, 600 a piece), the vertices in the first two slabs only.
    monkeypatch.setattr(curvature, "slab_ids", lambda p, n: (real(p, n) >= 1).astype(np.int16))
    monkeypatch.setattr(curvature, "PIECE_FACES", 600)
    pieces = principal_curvatures(v, f)
    assert np.array_equal(pieces[0], whole[0]) and np.array_equal(pieces[1], whole[1])
