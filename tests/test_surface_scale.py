"""Curvature at a fixed surface scale: analytic values and independence of the triangulation."""

import numpy as np
import pytest
import scipy.sparse as sp

from meshlab_spectral.testing import synthetic
from meshlab_spectral.testing.synthetic import midpoint_subdivide
from meshlab_spectral.core import heat
from meshlab_spectral.core.coarsen import coarsen_graph
from meshlab_spectral.core.dual_graph import dihedral_angles, face_adjacency
from meshlab_spectral.core.shape_index import face_areas, shape_index
from meshlab_spectral.core.heat import cotangent_laplacian, vertex_areas
from meshlab_spectral.core.surface_scale import edge_curvature_tensors, surface_curvature


def _field(v, f, radius):
    adj = face_adjacency(f)
    return surface_curvature(v, f, adj.edges, dihedral_angles(v, f, adj), radius), adj


def test_sphere_curvature_is_one_over_radius():
    v, f = synthetic.uv_sphere(2.0, 48, 64)
    fld, _ = _field(v, f, 0.2)
    inner = np.abs(v[f].mean(axis=1)[:, 2]) < 1.5  # away from the poles' slivers
    assert np.median(fld.k1[inner]) == pytest.approx(0.5, rel=0.03)
    assert np.median(fld.k2[inner]) == pytest.approx(0.5, rel=0.03)
    assert np.all(shape_index(fld.k1[inner], fld.k2[inner]) > 0.95)


def test_torus_curvatures_match_the_analytic_ones():
    v, f, ang = synthetic.torus(3.0, 1.0, 96, 48)
    ka, kb = synthetic.torus_curvatures(ang)
    fld, _ = _field(v, f, 0.15)
    # Mean absolute error against the analytic values at the faces' vertices.
    assert np.abs(fld.k1 - ka[f].mean(axis=1)).mean() < 0.03
    assert np.abs(fld.k2 - kb[f].mean(axis=1)).mean() < 0.05
    # Saddles on the inside of the ring, convex outside.
    inside = np.cos(ang[f][:, :, 1].mean(axis=1)) < -0.8
    assert np.all(fld.k2[inside] < 0) and np.all(fld.k1[inside] > 0)


def test_subdividing_the_triangles_does_not_change_the_field():
    # The same surface, its triangles split in place twice (16x the faces):
    # one-ring curvature changes there, the fixed-scale field must not.
    v, f, _ = synthetic.torus(3.0, 1.0, 48, 24)
    fld, _ = _field(v, f, 0.4)
    v2, f2, p2 = midpoint_subdivide(v, f)
    v3, f3, p3 = midpoint_subdivide(v2, f2)
    fine, _ = _field(v3, f3, 0.4)
    parent = p2[p3]
    si, si_fine = shape_index(fld.k1, fld.k2), shape_index(fine.k1, fine.k2)
    assert np.abs(si_fine - si[parent]).mean() < 0.01
    assert np.abs(fine.k1 - fld.k1[parent]).mean() < 0.04  # k1 is about 1 here
    # Without the fixed scale (a radius far below the triangles) the same
    # estimator reads the subdivided faces as flat and the old edges as folds.
    raw, _ = _field(v, f, 1e-3)
    raw_fine, _ = _field(v3, f3, 1e-3)
    assert np.abs(shape_index(raw_fine.k1, raw_fine.k2) - shape_index(raw.k1, raw.k2)[parent]
                  ).mean() > 0.05  # 5x the bound the fixed scale meets


def test_refining_one_region_moves_the_field_less_than_the_triangle_signal():
    # Half the torus subdivided: compare with the per-vertex angle sum (a one-ring signal).
    v, f, _ = synthetic.torus(3.0, 1.0, 48, 24)
    half = v[f].mean(axis=1)[:, 0] > 0
    v2, f2, parent = midpoint_subdivide(v, f, half)
    a, _ = _field(v, f, 0.4)
    b, _ = _field(v2, f2, 0.4)
    moved = np.abs(shape_index(b.k1, b.k2) - shape_index(a.k1, a.k2)[parent])
    assert np.percentile(moved, 95) < 0.03


def test_normal_cycle_tensor_integrates_the_mean_curvature():
    # Sum over edges of beta |e| / 2 is the integral of the mean curvature; on a
    # sphere of radius R that is 4 pi R; the trace of the summed tensor is twice it.
    v, f = synthetic.uv_sphere(1.5, 64, 96)
    adj = face_adjacency(f)
    q = edge_curvature_tensors(v, adj.edges, dihedral_angles(v, f, adj), len(v))
    assert q[:, :3].sum() == pytest.approx(2 * 4 * np.pi * 1.5, rel=0.01)


def test_cotangent_laplacian_is_psd_with_zero_row_sums_and_reproduces_area():
    v, f, _ = synthetic.torus(3.0, 1.0, 32, 16)
    lap = cotangent_laplacian(v, f)
    assert abs(lap - lap.T).max() < 1e-12
    assert np.abs(np.asarray(lap.sum(axis=1))).max() < 1e-10
    assert np.linalg.eigvalsh(lap.toarray()).min() > -1e-9
    assert vertex_areas(v, f).sum() == pytest.approx(face_areas(v, f).sum())
    # The Dirichlet energy of a linear function x on the torus is its gradient's squared
    # norm integrated over the surface; for a flat plane patch it is exactly the area.
    pv, pf = synthetic.saddle_patch(21, 1.0)
    flat = pv.copy()
    flat[:, 2] = 0
    x = flat[:, 0]
    energy = x @ (cotangent_laplacian(flat, pf) @ x)
    assert energy == pytest.approx(face_areas(flat, pf).sum(), rel=1e-9)


def test_equal_area_coarsening_ignores_where_triangles_are_small():
    # A strip whose left half has 16x smaller cells: plain matching gives the
    # fine half most aggregates; equal-area matching gives both halves about
    # as many as their areas.
    nx, ny = 64, 16
    area = np.where(np.arange(nx * ny) % nx < nx // 2, 1.0 / 16, 1.0)
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    cols = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    a = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nx * ny,) * 2)
    a = a + a.T
    left = np.arange(nx * ny) % nx < nx // 2

    def share_of_fine_half(equal):
        c = coarsen_graph(a, area, area, 80, equal_area=equal)
        fine = np.unique(c.groups[left]).size
        return fine / (fine + np.unique(c.groups[~left]).size)

    assert share_of_fine_half(False) > 0.35
    # The fine half holds 1/17 of the area.
    assert share_of_fine_half(True) < 0.2


def test_area_model_scores_are_in_the_face_count_models_units():
    # On an evenly meshed torus the area model's cut scores must be of the same size as
    # the face-count model's (so the thresholds carry over); the earlier area model's
    # were an order of magnitude larger.
    from meshlab_spectral.core.segmentation import segment

    v, f, _ = synthetic.torus(3.0, 1.0, 120, 40)
    z = np.zeros(len(v))
    # The same cut ranking in both (the ranking options can pick another second cut of
    # a torus, whose cuts all cost about the same): the units are what is compared.
    scores = {vol: [s.score for s in segment(v, f, z, z, 3, volume=vol, curvature_scale=0.02,
                                              coarsen=0, refine_rounds=0, directions=0,
                                              near_tie=0.0).hierarchy.splits]
              for vol in ("degree", "area")}
    for a, d in zip(scores["area"], scores["degree"]):
        assert 0.75 < a / d < 1.25, scores


def test_concavity_reads_the_more_concave_of_the_edge_angle_and_the_bend():
    from meshlab_spectral.core.dual_graph import face_adjacency
    from meshlab_spectral.core.weights import edge_weights

    # Two triangles folded along their shared edge: convex by 0.2 rad.
    h = np.tan(0.1)
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, -h], [0.5, -1, -h]], float)
    f = np.array([[0, 1, 2], [1, 0, 3]])
    adj = face_adjacency(f)
    plain = edge_weights(v, f, adj, np.full(2, np.nan), si_rule=None, concavity=20.0)
    assert plain[0] == pytest.approx(1.0)  # convex, no convexity factor
    bent = edge_weights(v, f, adj, np.full(2, np.nan), si_rule=None, concavity=20.0,
                        bend=np.array([-0.5]))
    assert bent[0] == pytest.approx(np.exp(-20 * 0.5 / np.pi))
    nan = edge_weights(v, f, adj, np.full(2, np.nan), si_rule=None, concavity=20.0,
                       bend=np.array([np.nan]))
    assert nan[0] == pytest.approx(plain[0])


def _field_on_cells(v, f, radius):
    """The field with the heat step solved on cells (as on a mesh above EXACT_MAX_VERTICES)."""
    adj = face_adjacency(f)
    return surface_curvature(v, f, adj.edges, dihedral_angles(v, f, adj), radius, exact_max=0)


def test_the_heat_step_on_cells_matches_the_analytic_torus():
    # A fine torus (cells of a quarter radius hold several vertices each): the same
    # analytic bounds as the exact solve's, and close to the exact solve itself.
    v, f, ang = synthetic.torus(3.0, 1.0, 288, 144)
    _, n_cells = heat._cells(v, f, 0.125)
    assert len(v) >= 4 * n_cells
    ka, kb = synthetic.torus_curvatures(ang)
    cells = _field_on_cells(v, f, 0.5)
    exact, _ = _field(v, f, 0.5)
    # (Averaging over half the tube's radius biases both solves alike, by ~0.03 and ~0.06.)
    for k_cells, k_exact, k_true in ((cells.k1, exact.k1, ka), (cells.k2, exact.k2, kb)):
        err, err_exact = (np.abs(k - k_true[f].mean(axis=1)).mean() for k in (k_cells, k_exact))
        assert err < err_exact + 0.01 and err < 0.07
    si_cells, si_exact = shape_index(cells.k1, cells.k2), shape_index(exact.k1, exact.k2)
    assert np.abs(si_cells - si_exact).mean() < 0.01
    # Each vertex reads a Gaussian mean of the nearby cells, not its cell's value
    # alone (that would be 0.021 here).
    x, x_exact = cells.vertex_tensor, exact.vertex_tensor
    assert np.sqrt(((x - x_exact) ** 2).sum(axis=1).mean() / (x_exact ** 2).sum(axis=1).mean()) < 0.016
    # A coarser solve that ignored the diffusion (each cell its own density) is not
    # this close: the cells' equation carries the smoothing.
    adj = face_adjacency(f)
    q = edge_curvature_tensors(v, adj.edges, dihedral_angles(v, f, adj), len(v))
    mass = vertex_areas(v, f)
    cot = heat.corner_cotangents(v, f)
    x_cells = heat.coarse_heat_step(v, f, cot, q, mass, 0.5 * 0.5 ** 2, 0.125)
    x_none = heat.coarse_heat_step(v, f, cot, q, mass, 0.0, 0.125)
    rms = np.sqrt(((x_cells - exact.vertex_tensor) ** 2).sum(axis=1).mean())
    rms_none = np.sqrt(((x_none - exact.vertex_tensor) ** 2).sum(axis=1).mean())
    assert rms < 0.5 * rms_none


def test_the_heat_step_on_cells_keeps_a_thin_walls_two_sides_apart():
    # Two parallel spheres 0.01 apart share the grid's cubes but not their cells:
    # each keeps its own curvature sign (both convex outward here: k > 0).
    v1, f1 = synthetic.uv_sphere(1.0, 96, 128)
    v2, f2 = synthetic.uv_sphere(0.99, 96, 128)
    v = np.vstack([v1, v2[:, :]])
    f = np.vstack([f1, f2[:, ::-1] + len(v1)])  # the inner sphere faces inwards: concave
    fld = _field_on_cells(v, f, 0.2)
    outer, inner = np.arange(len(f)) < len(f1), np.arange(len(f)) >= len(f1)
    assert np.median(fld.k1[outer]) == pytest.approx(1.0, rel=0.05)
    assert np.median(fld.k2[inner]) == pytest.approx(-1 / 0.99, rel=0.05)


def test_the_heat_step_on_cells_does_not_follow_the_triangles():
    # Half the torus subdivided twice, both solved on cells.
    v, f, _ = synthetic.torus(3.0, 1.0, 96, 48)
    half = v[f].mean(axis=1)[:, 0] > 0
    v2, f2, p2 = midpoint_subdivide(v, f, half)
    a = _field_on_cells(v, f, 0.4)
    b = _field_on_cells(v2, f2, 0.4)
    moved = np.abs(shape_index(b.k1, b.k2) - shape_index(a.k1, a.k2)[p2])
    assert np.percentile(moved, 95) < 0.03


def test_the_cells_conjugate_gradients_reach_their_tolerance_or_say_so():
    # A 2-D grid heat step (M + t L, SPD, diagonally dominant) with six right-hand
    # sides against scipy's direct solve: within the relative tolerance (float32
    # iterates, 1e-6 residual); too few steps is an error, not a silent wrong field.
    from scipy.sparse.linalg import spsolve

    n = 40
    line = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    lap = sp.kronsum(line, line).tocsr()
    system = (sp.identity(n * n) + 8.0 * lap).tocsr()
    rhs = np.random.default_rng(3).normal(size=(n * n, 6))
    exact = spsolve(system.tocsc(), rhs)
    x = heat._jacobi_cg(system, rhs)
    assert x.dtype == np.float64
    err = np.abs(x - exact).max(axis=0) / np.abs(exact).max(axis=0)
    assert err.max() < 1e-4
    with pytest.raises(RuntimeError, match="did not converge in 3 steps"):
        heat._jacobi_cg(system, rhs, max_iter=3)


def test_corner_cotangents_by_hand():
    # A right isosceles triangle: 90 degrees at corner 0 (cot 0), 45 at the others (cot 1);
    # a triangle with a 120-degree corner: cot -1/sqrt(3) clamped to 0, 30 degrees at the
    # others (cot sqrt(3)); a degenerate one: 0 everywhere.
    s3 = np.sqrt(3.0)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [0, 0, 0], [1, 0, 0], [0.5, 0.5 / s3, 0],
                  [0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    f = np.array([[0, 1, 2], [5, 3, 4], [6, 7, 8]])
    expect = np.array([[0, 1, 1], [0, s3, s3], [0, 0, 0]])
    assert np.allclose(heat.corner_cotangents(v, f), expect)
    # Given the areas (twice the area is |u x w| at every corner) the same values.
    assert np.allclose(heat.corner_cotangents(v, f, face_areas(v, f)), expect)
    # The Laplacian is built from them: L_01 of the first face is -(cot at corner 2) / 2.
    lap = cotangent_laplacian(v, f)
    assert lap[0, 1] == pytest.approx(-0.5) and lap[1, 2] == pytest.approx(0.0)


def test_the_cells_conductances_are_the_laplacians_dual_edges():
    # The cells' system from the faces' corners equals the one from the full Laplacian's
    # entries (the dual edge -L_ij |e_ij| of every mesh edge between two cells, summed per
    # cell pair): a zero diffusion time would hide it, so compare the solved fields with a
    # reference built from the Laplacian here.
    from scipy.sparse.linalg import spsolve

    v, f, _ = synthetic.torus(n_major=48, n_minor=24)
    adj = face_adjacency(f)
    q = edge_curvature_tensors(v, adj.edges, dihedral_angles(v, f, adj), len(v))
    mass = vertex_areas(v, f)
    t, cell = 0.5 * 0.8 ** 2, 0.3
    cells, m = heat._cells(v, f, cell)
    lap = sp.coo_matrix(cotangent_laplacian(v, f))
    between = (lap.row != lap.col) & (cells[lap.row] != cells[lap.col])
    i, j = lap.row[between], lap.col[between]
    flux = sp.csr_matrix((-lap.data[between] * np.linalg.norm(v[i] - v[j], axis=1),
                          (cells[i], cells[j])), shape=(m, m)).tocoo()
    cm = np.bincount(cells, weights=mass, minlength=m)
    centre = np.stack([np.bincount(cells, weights=mass * v[:, k], minlength=m)
                       for k in range(3)], axis=1) / cm[:, None]
    conduct = sp.csr_matrix((flux.data / np.linalg.norm(centre[flux.row] - centre[flux.col],
                                                        axis=1), (flux.row, flux.col)), (m, m))
    system = sp.diags(cm) + t * (sp.diags(np.asarray(conduct.sum(axis=1)).ravel()) - conduct)
    qc = np.stack([np.bincount(cells, weights=q[:, k], minlength=m) for k in range(6)], axis=1)
    xc = spsolve(system.tocsc(), qc)
    x = heat.coarse_heat_step(v, f, heat.corner_cotangents(v, f), q, mass, t, cell)
    # Each vertex reads the Gaussian mean of its own and the neighbouring cells: at the
    # cell holding most of a vertex's weight the two fields agree to the solver's tolerance.
    near = (conduct + sp.identity(m, format="csr")).tocsr()
    w = np.exp(-((v[:, None, :] - centre[None, :, :]) ** 2).sum(axis=2) / cell ** 2) * cm
    w = w * (near[cells].toarray() != 0)
    reference = (w @ xc) / w.sum(axis=1, keepdims=True)
    assert np.abs(x - reference).max() < 1e-4 * np.abs(reference).max()


def test_face_signals_reuse_the_graphs_dihedral_angles():
    # Two nearby spheres: the graph links them (NEAR links after the manifold edges), so
    # its angle array is longer than the mesh's edges; its first part is theirs.
    from meshlab_spectral.core import presets, stages
    from meshlab_spectral.core.geometry import mesh_geometry
    from meshlab_spectral.core.repair import prepare_mesh

    a_v, a_f = synthetic.uv_sphere(1.0, 16, 24)
    v0 = np.vstack([a_v, a_v + [2.01, 0, 0]])
    f0 = np.vstack([a_f, a_f + len(a_v)])
    prep = prepare_mesh(v0, f0, "two spheres")
    params = presets.resolve_options("surface", {"proximity": 0.5})
    v = prep.vertices * prep.scale
    geometry = mesh_geometry(v, prep.faces, prep.adjacency, prep.areas, params, prep.n_components)
    assert len(geometry.theta) > len(prep.adjacency.pairs)
    zero = np.zeros(len(v))
    own = stages.face_signals(v, prep.faces, prep.adjacency, prep.areas, prep.scale, zero, zero,
                              params, geometry.scale)
    shared = stages.face_signals(v, prep.faces, prep.adjacency, prep.areas, prep.scale, zero,
                                 zero, params, geometry.scale, geometry.theta)
    assert np.array_equal(own.shape_index, shared.shape_index, equal_nan=True)
    assert np.array_equal(own.field_at(0.006, concave=True).vertex_tensor,
                          shared.field_at(0.006, concave=True).vertex_tensor)


def test_a_heat_operator_of_another_mesh_is_refused():
    v, f, _ = synthetic.torus(n_major=24, n_minor=12)
    other = heat.HeatOperator(*synthetic.torus(n_major=12, n_minor=12)[:2])
    q = np.ones((len(v), 1))
    with pytest.raises(ValueError, match="another mesh"):
        heat.heat_step(v, f, q, 0.5, operator=other)
    own = heat.HeatOperator(v, f)
    assert np.allclose(heat.heat_step(v, f, q, 0.5, operator=own), heat.heat_step(v, f, q, 0.5))
