"""Per-face formulas in blocks of rows give the single pass's values bit for bit."""
import numpy as np
import pytest

from meshlab_spectral.core import chunks
from meshlab_spectral.core.dual_graph import dihedral_angles, face_adjacency, face_normals
from meshlab_spectral.core.shape_index import face_areas, face_centers
from meshlab_spectral.testing import synthetic


@pytest.mark.parametrize("block", [1, 7, 100, 10**9])
def test_by_rows_equals_one_pass_for_any_block_size(block):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(53, 3))
    def formula(rows):
        return np.cross(x[rows], np.ones(3)) / np.linalg.norm(x[rows], axis=1)[:, None]

    assert np.array_equal(chunks.by_rows(formula, 53, block), formula(slice(0, 53)))


def test_by_rows_of_nothing_keeps_the_formulas_shape():
    out = chunks.by_rows(lambda rows: np.zeros((len(range(*rows.indices(0))), 3)), 0, 4)
    assert out.shape == (0, 3)


def test_face_quantities_do_not_depend_on_the_block_size(monkeypatch):
    # A sphere, its areas, normals, centres and dihedral angles with blocks of 5 faces
    # against one block: equal bit for bit (and the areas add up to about 4 pi).
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    adj = face_adjacency(f)
    whole = (face_areas(v, f), face_normals(v, f), face_centers(v, f), dihedral_angles(v, f, adj))
    monkeypatch.setattr(chunks, "ROWS_PER_BLOCK", 5)
    blocks = (face_areas(v, f), face_normals(v, f), face_centers(v, f), dihedral_angles(v, f, adj))
    for a, b in zip(whole, blocks):
        assert np.array_equal(a, b)
    assert abs(whole[0].sum() - 4 * np.pi) < 0.03 * 4 * np.pi


def test_index_dtype_narrows_only_while_indices_fit():
    assert chunks.index_dtype(0) is np.int32
    assert chunks.index_dtype(2**31 - 1) is np.int32
    assert chunks.index_dtype(2**31) is np.int64


def test_working_copy_index_arrays_are_int32_and_give_the_same_adjacency():
    # The narrow index arrays must describe the same graph as int64 ones: compare
    # with the adjacency of the same faces given as int64 (dtype must not matter).
    from meshlab_spectral.core.repair import prepare_mesh
    v, f = synthetic.torus(n_major=24, n_minor=12)[:2]
    prep = prepare_mesh(v, f.astype(np.int64))
    assert prep.faces.dtype == np.int32
    assert prep.adjacency.pairs.dtype == np.int32 and prep.adjacency.edges.dtype == np.int32
    # The input's int32 faces are checked in place, not copied to int64 (24 bytes a face).
    from meshlab_spectral.core.mesh_checks import check_arrays
    f32 = f.astype(np.int32)
    assert np.shares_memory(check_arrays(v, f32)[1], f32)
    wide = face_adjacency(prep.faces.astype(np.int64))
    assert np.array_equal(wide.pairs, prep.adjacency.pairs)
    assert np.array_equal(wide.edges, prep.adjacency.edges)


@pytest.mark.parametrize("drop", [0, 7])
def test_curvature_copy_numbers_vertices_as_unique_does(drop):
    # Oracle: np.unique(faces, return_inverse=True), the numbering the copy had before.
    from meshlab_spectral.meshlab.curvature import _curvature_copy
    rng = np.random.default_rng(3)
    v = rng.normal(size=(40, 3))
    f = rng.integers(0, 40, size=(60, 3))
    f[f < drop] = drop  # vertices 0..drop-1 unreferenced
    used, cv, cf = _curvature_copy(v, f)
    u, inv = np.unique(f, return_inverse=True)
    assert np.array_equal(used, u)
    assert np.array_equal(cv, v[u])
    assert np.array_equal(cf, inv.reshape(f.shape)) and cf.dtype == np.int32


def test_compact_ids_is_uniques_inverse():
    rng = np.random.default_rng(11)
    ids = rng.integers(0, 30, size=200) * 3  # gaps: most ids in 0..89 are absent
    got = chunks.compact_ids(ids, 90)
    assert np.array_equal(got, np.unique(ids, return_inverse=True)[1])
    assert got.dtype == chunks.index_dtype(90)


def _lexsort_groups(rows):
    """The oracle: a lexsort over every column, the row index breaking ties."""
    n, k = rows.shape
    order = np.lexsort((np.arange(n),) + tuple(rows[:, j] for j in range(k - 1, -1, -1)))
    ordered = rows[order]
    new = np.ones(n, bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return order, new


def _groups(order, new):
    """Each group of equal rows as a tuple of row ids, in the order found."""
    starts = np.flatnonzero(new)
    return sorted(tuple(g) for g in np.split(order, starts[1:]))


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.float64])
def test_equal_rows_groups_as_a_lexsort_does(dtype):
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 4, (500, 3)).astype(dtype)  # many repeats
    if dtype == np.float64:
        rows[rows == 0] = -0.0  # -0.0 and 0.0 are equal rows
        rows[::7, 1] = 0.0
    order, new = chunks.equal_rows(rows)
    want_order, want_new = _lexsort_groups(rows)
    assert sorted(order.tolist()) == list(range(500))
    assert _groups(order, new) == _groups(want_order, want_new)
    # Within a group the ids increase, so the first is the smallest.
    for g in _groups(order, new):
        assert list(g) == sorted(g)


def test_equal_rows_is_exact_when_every_hash_collides(monkeypatch):
    # All multipliers 0: every row hashes to 0, so different rows share a hash and
    # the grouping must come from the exact comparison (the lexsort fallback).
    monkeypatch.setattr(chunks, "_HASH_MULTIPLIERS", (0, 0, 0, 0))
    rows = np.array([[2, 1], [1, 5], [2, 1], [0, 0], [1, 5], [2, 1]])
    order, new = chunks.equal_rows(rows)
    assert _groups(order, new) == [(0, 2, 5), (1, 4), (3,)]


def test_equal_rows_takes_minus_zero_for_zero():
    # -0.0 == 0.0 but their bits differ: both must hash alike, or the group is split
    # or out of order (the welding's "first vertex at the same position").
    rows = np.array([[-0.0, 1.0], [0.0, 1.0], [-0.0, 1.0], [3.0, 0.0], [3.0, -0.0]])
    order, new = chunks.equal_rows(rows)
    groups = [tuple(g) for g in np.split(order, np.flatnonzero(new)[1:])]
    assert sorted(groups) == [(0, 1, 2), (3, 4)]


@pytest.mark.parametrize("bits", [64, 30, 25, 12])
def test_order_by_pairs_is_the_lexsort_in_one_key_in_buckets_or_falling_back(bits, monkeypatch):
    # span 1000 and 5000 rows take 23 bits: 64 one key, 30 eight buckets of lo, 25 250
    # buckets, 12 the lexsort itself. Many ties (the row order must decide).
    monkeypatch.setattr(chunks, "KEY_BITS", bits)
    rng = np.random.default_rng(bits)
    lo = rng.integers(0, 1000, 5000).astype(np.int32)
    hi = rng.integers(0, 30, 5000).astype(np.int32) * 33
    want = sorted(range(5000), key=lambda i: (lo[i], hi[i], i))
    assert np.array_equal(chunks.order_by_pairs(lo, hi, 1000), want)


@pytest.mark.parametrize("bits", [64, 14, 6])
def test_face_adjacency_is_the_brute_force_one_whichever_sort_path(bits, monkeypatch):
    # Random triangles on 12 vertices: boundary, manifold and non-manifold edges.
    monkeypatch.setattr(chunks, "KEY_BITS", bits)
    rng = np.random.default_rng(7)
    f = np.array([rng.choice(12, 3, replace=False) for _ in range(40)])
    count = {}
    for i, face in enumerate(f.tolist()):
        for j in range(3):
            count.setdefault(tuple(sorted((face[j], face[(j + 1) % 3]))), []).append(i)
    adj = face_adjacency(f)
    assert sorted(map(tuple, adj.pairs.tolist())) == sorted(
        tuple(v) for v in count.values() if len(v) == 2)
    assert sorted(map(tuple, adj.edges.tolist())) == sorted(k for k, v in count.items() if len(v) == 2)
    assert sorted(map(tuple, adj.nonmanifold_edges.tolist())) == sorted(
        k for k, v in count.items() if len(v) > 2)
    assert adj.n_boundary_edges == sum(len(v) == 1 for v in count.values())
    # Edge order: by (lo, hi), as every stage after it reads them.
    keys = adj.edges[:, 0].astype(np.int64) * 12 + adj.edges[:, 1]
    assert np.all(np.diff(keys) > 0)


def test_slab_ids_cut_the_longest_axis_into_equal_counts():
    rng = np.random.default_rng(4)
    p = rng.uniform(size=(1000, 3)) * [1.0, 5.0, 2.0]
    slab = chunks.slab_ids(p, 4)
    assert np.array_equal(np.bincount(slab), [250] * 4)
    # Consecutive along y: every point of slab i lies below every point of slab i + 1.
    for i in range(3):
        assert p[slab == i, 1].max() < p[slab == i + 1, 1].min()
    assert np.array_equal(chunks.slab_ids(p, 1), np.zeros(1000))
