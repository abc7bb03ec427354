"""The working copy (core.repair): orientation and welding, checked against the
flips and seams the tests make themselves (no pymeshlab)."""

import numpy as np
import pytest

from meshlab_spectral.testing import synthetic
from meshlab_spectral.core.dual_graph import face_adjacency, face_normals
from meshlab_spectral.core.repair import prepare_mesh


def _sphere():
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    assert face_adjacency(f).boundary_edges.size == 0      # closed, welded
    return v, f


def _outward(v, f):
    return (face_normals(v, f) * v[f].mean(axis=1)).sum(axis=1) > 0


def test_randomly_flipped_faces_are_flipped_back_and_reported():
    v, f = _sphere()
    assert _outward(v, f).all()
    rng = np.random.default_rng(3)
    flip = rng.random(len(f)) < 0.3
    bad = np.where(flip[:, None], f[:, ::-1], f)
    prep = prepare_mesh(v, bad)
    assert _outward(prep.vertices, prep.faces).all()
    # Exactly the faces the test flipped were reversed (the oracle is the test's own flip).
    np.testing.assert_array_equal(prep.flipped, flip[prep.input_face])
    assert any(f"{int(flip.sum())} faces flipped" in n for n in prep.notes)
    assert not any("cannot be oriented" in n for n in prep.notes)


def test_an_inside_out_closed_mesh_is_turned_outward():
    v, f = _sphere()
    prep = prepare_mesh(v, f[:, ::-1])
    assert prep.flipped.all() and _outward(prep.vertices, prep.faces).all()
    assert any("1 closed component(s) were inside out" in n for n in prep.notes)


def test_a_moebius_strip_is_reported_as_not_orientable():
    n = 24
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    centre = np.stack([np.cos(t), np.sin(t), np.zeros(n)], 1)
    axis = np.stack([np.cos(t / 2) * np.cos(t), np.cos(t / 2) * np.sin(t), np.sin(t / 2)], 1)
    v = np.concatenate([centre - 0.3 * axis, centre + 0.3 * axis])   # i: inner, n + i: outer
    faces = []
    for i in range(n):
        j = (i + 1) % n
        a, b = i, n + i
        c, d = (j, n + j) if j else (n + j, j)  # the half twist swaps the sides at the seam
        faces += [(a, c, b), (b, c, d)]
    prep = prepare_mesh(v, np.array(faces))
    assert any("cannot be oriented consistently" in note for note in prep.notes)


def _hemispheres(v, f, offset):
    """The sphere cut at z = 0 into two hemispheres whose seam vertices are
    written twice, the copies moved by ``offset`` (an unwelded seam)."""
    c = v[f].mean(axis=1)
    top = c[:, 2] > 0
    seam = np.unique(f[top][np.isin(f[top], f[~top])])
    copy = np.arange(len(v))
    copy[seam] = len(v) + np.arange(seam.size)
    v2 = np.concatenate([v, v[seam] + offset])
    f2 = np.where(top[:, None], copy[f], f)
    return v2, f2, seam.size


def test_an_unwelded_seam_is_welded_exactly_and_within_the_tolerance():
    v, f = _sphere()
    for offset, exact in ((0.0, True), (1e-9, False)):
        v2, f2, n_seam = _hemispheres(v, f, offset)
        assert face_adjacency(f2).boundary_edges.size > 0  # two open hemispheres
        prep = prepare_mesh(v2, f2)
        assert face_adjacency(prep.faces).boundary_edges.size == 0, offset
        assert prep.defects["welded"] == n_seam
        note = next(n for n in prep.notes if "welded" in n)
        assert (f"{n_seam} exact duplicates" in note) == exact
        assert ("boundary vertices within" in note) == (not exact)


def test_a_gap_wider_than_the_tolerance_stays_open():
    v, f = _sphere()
    v2, f2, _ = _hemispheres(v, f, 1e-3)        # 1e-3 of a ~3.5 diagonal >> 1e-7
    prep = prepare_mesh(v2, f2)
    assert prep.defects["welded"] == 0
    assert face_adjacency(prep.faces).boundary_edges.size > 0
    assert not any("welded" in n for n in prep.notes)
    # weld_tolerance=0: exact duplicates are still welded, the 1e-9 seam is not.
    for offset, closed in ((0.0, True), (1e-9, False)):
        v3, f3, _ = _hemispheres(v, f, offset)
        prep = prepare_mesh(v3, f3, weld_tolerance=0.0)
        assert (face_adjacency(prep.faces).boundary_edges.size == 0) == closed, offset


def test_a_prepared_mesh_is_used_only_for_the_arrays_it_was_made_from():
    import pytest

    from meshlab_spectral.core.segmentation import segment
    from meshlab_spectral.errors import ParameterError

    v, f = synthetic.uv_sphere(1.0, 12, 16)
    k = np.ones(v.shape[0])
    prep = prepare_mesh(v, f)
    assert prep.matches(v, f) and prep.matches(v.copy(), f.copy())  # same contents
    seg = segment(v, f, k, k, 2, prepared=prep)
    assert seg.labels.shape == (f.shape[0],)
    other = v * 2.0
    assert not prep.matches(other, f)
    with pytest.raises(ParameterError, match="prepared= was made from other arrays"):
        segment(other, f, k, k, 2, prepared=prep)
    # Edited in place after preparing: the working copy is stale and must be refused.
    v[0] += 0.5
    assert not prep.matches(v, f)
    with pytest.raises(ParameterError, match="prepared= was made from other arrays"):
        segment(v, f, k, k, 2, prepared=prep)
    g = f.copy()
    g[0] = g[0, ::-1]
    assert not prep.matches(prepare_mesh(v, f).source[0], g)
    # Without a checksum only the very same array objects match.
    quick = prepare_mesh(v, f, checksum=False)
    assert quick.matches(v, f) and not quick.matches(v.copy(), f)


@pytest.mark.parametrize("root_flipped", [False, True])
def test_an_open_surface_keeps_the_orientation_most_of_its_area_had(root_flipped):
    # An open cap (no inside or outside): 70 % of its faces, by count and about by
    # area, reversed at random. The working copy takes the majority's orientation,
    # i.e. it reverses the other 30 %, whichever face the orientation walk starts from.
    v, f = _sphere()
    cap = f[v[f].mean(axis=1)[:, 2] > 0.2]
    rng = np.random.default_rng(5)
    flip = rng.random(len(cap)) < 0.7
    flip[0] = root_flipped
    bad = np.where(flip[:, None], cap[:, ::-1], cap)
    prep = prepare_mesh(v, bad)
    assert prep.n_faces == len(cap)
    np.testing.assert_array_equal(prep.flipped, ~flip[prep.input_face])
    assert not _outward(prep.vertices, prep.faces).any()   # the majority faced inward


def test_a_one_shot_working_copy_of_a_clean_mesh_is_the_input_read_only():
    # segment() and segment_meshset() prepare and segment at once: a clean mesh keeps
    # the input's arrays (no second copy for the whole run), behind read-only views, and
    # the caller's arrays stay writable. A copy kept for later calls has its own arrays,
    # so editing the input in place cannot change it.
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    f = f.astype(np.int32)
    once = prepare_mesh(v, f, checksum=False)
    assert not once.has_defects
    assert np.shares_memory(once.vertices, v) and np.shares_memory(once.faces, f)
    assert not once.vertices.flags.writeable and not once.faces.flags.writeable
    assert v.flags.writeable and f.flags.writeable
    kept = prepare_mesh(v, f)
    assert not np.shares_memory(kept.vertices, v) and not np.shares_memory(kept.faces, f)
    for a, b in ((once.vertices, kept.vertices), (once.faces, kept.faces),
                 (once.partner, kept.partner), (once.vertex_map, kept.vertex_map)):
        assert np.array_equal(a, b)


def test_a_one_shot_working_copy_of_a_mesh_with_defects_is_its_own():
    # Welded seam and a dropped duplicate face: the working arrays differ from the input,
    # so they are new arrays, the same as the kept copy's.
    v, f = synthetic.uv_sphere(1.0, 12, 16)
    v2 = np.vstack([v, v[:1]])
    f2 = np.vstack([f, f[:1]])
    f2[0, 0] = len(v)  # face 0 uses the duplicate of vertex 0
    once = prepare_mesh(v2, f2, checksum=False)
    kept = prepare_mesh(v2, f2)
    assert once.defects["welded"] == 1 and once.defects["duplicate"] == 1
    assert not np.shares_memory(once.vertices, v2) and not np.shares_memory(once.faces, f2)
    assert np.array_equal(once.vertices, kept.vertices) and np.array_equal(once.faces, kept.faces)
    assert np.array_equal(once.partner, kept.partner)


@pytest.mark.parametrize("where", ["in the surface", "alone, as a pillow", "alone, reversed"])
def test_a_repeated_face_is_found_in_a_surface_or_as_a_pillow_of_two(where):
    # In a surface the copy makes its three edges non-manifold; two lone faces on the same
    # corners are manifold, each linked to the other across all three edges.
    v, f = synthetic.uv_sphere(1.0, n_rings=10, n_around=12)
    if where == "in the surface":
        f2 = np.vstack([f, f[5:6]])
    else:
        tri = np.array([[0, 1, 2]]) + len(v)
        v = np.vstack([v, [[3.0, 0, 0], [4.0, 0, 0], [3.0, 1, 0]]])
        f2 = np.vstack([f, tri, tri if where == "alone, as a pillow" else tri[:, ::-1]])
    prep = prepare_mesh(v, f2, "with a repeated face")
    assert prep.defects["duplicate"] == 1
    assert prepare_mesh(v, f2[:-1], "without it").defects["duplicate"] == 0


def test_the_adjacency_knows_which_neighbours_disagree_and_the_working_copy_agrees():
    # A consistently oriented sphere with known faces reversed: two neighbours walk their
    # edge the same way exactly when one of them was reversed (oracle: the corners).
    v, f = synthetic.uv_sphere(1.0, n_rings=12, n_around=16)
    rev = np.random.default_rng(3).random(len(f)) < 0.3
    f2 = np.where(rev[:, None], f[:, ::-1], f)
    adj = face_adjacency(f2)
    p, q = adj.pairs[:, 0], adj.pairs[:, 1]
    assert np.array_equal(adj.same_direction, rev[p] ^ rev[q])
    def forward(face_ids):  # the face walks the edge from edges[:, 0] to edges[:, 1]
        ff, a, b = f2[face_ids], adj.edges[:, 0], adj.edges[:, 1]
        return (((ff[:, 0] == a) & (ff[:, 1] == b)) | ((ff[:, 1] == a) & (ff[:, 2] == b))
                | ((ff[:, 2] == a) & (ff[:, 0] == b)))

    assert np.array_equal(adj.same_direction, forward(p) == forward(q))
    prep = prepare_mesh(v, f2, "flipped sphere")
    assert prep.defects["flipped"] == int(rev.sum()) and not prep.adjacency.same_direction.any()
