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
