"""The thickness factor: where the surface's thickness (shape diameter) changes, at a
fixed surface scale; pymeshlab's shape diameter on analytic solids."""

import numpy as np
import pytest

from meshlab_spectral.core.dual_graph import face_adjacency
from meshlab_spectral.core.segmentation import segment
from meshlab_spectral.core.weights import thickness_factor
from meshlab_spectral.errors import ParameterError
from meshlab_spectral.testing import synthetic
from meshlab_spectral.testing.synthetic import midpoint_subdivide


def _step_diameters(v):
    # A torus whose tube is 6x thicker on one side of the plane x = 0 (as a leg
    # leaving a body): only the thickness marks the two places where it changes.
    return np.where(v[:, 0] > 0, 6.0, 1.0)


def _factor_by_band(v, f, radius, bands, strength=6.0):
    adj = face_adjacency(f)
    g = thickness_factor(v, f, adj.pairs, _step_diameters(v), radius, strength)
    x = np.abs(v[f].mean(axis=1)[adj.pairs].mean(axis=1)[:, 0])
    return np.array([g[(x >= lo) & (x < hi)].mean() for lo, hi in bands])


BANDS = [(0.0, 0.25), (0.25, 0.5), (0.5, 1.0), (2.5, 4.0)]


def test_the_factor_is_low_where_the_thickness_changes_and_1_along_a_part():
    v, f, _ = synthetic.torus(3.0, 1.0, 96, 24)
    near, mid, off, far = _factor_by_band(v, f, 0.4, BANDS)
    # exp(-6 g), g = the change of the averaged log diameter over a radius: log 6 = 1.8
    # spread over about two radii gives g ~ 0.5 at the step, nothing far from it.
    assert near < 0.3 and near < mid < off
    assert far > 0.97


def test_the_factor_does_not_follow_the_triangles():
    # The same surface with every triangle split in two rounds (16x the faces): the
    # factor at a fixed scale stays. Without averaging (a radius far below the
    # triangles, the strength scaled so that the same change per length costs the
    # same) the step is one edge wide: the band around it holds fewer low links on
    # the fine mesh, and its factor follows the triangles.
    v, f, _ = synthetic.torus(3.0, 1.0, 96, 24)
    v2, f2, _ = midpoint_subdivide(v, f)
    v3, f3, _ = midpoint_subdivide(v2, f2)
    coarse, fine = _factor_by_band(v, f, 0.4, BANDS), _factor_by_band(v3, f3, 0.4, BANDS)
    assert np.abs(coarse - fine).max() < 0.05
    raw, raw_fine = (_factor_by_band(x, y, 1e-3, BANDS, strength=6.0 * 0.4 / 1e-3)
                     for x, y in ((v, f), (v3, f3)))
    assert np.abs(raw - raw_fine).max() > 0.1


def test_a_constant_or_missing_thickness_changes_nothing():
    v, f, _ = synthetic.torus(3.0, 1.0, 48, 24)
    pairs = face_adjacency(f).pairs
    assert np.allclose(thickness_factor(v, f, pairs, np.full(len(v), 2.5), 0.4, 6.0), 1.0)
    assert np.array_equal(thickness_factor(v, f, pairs, _step_diameters(v), 0.4, 0.0),
                          np.ones(len(pairs)))
    # Rays that found no other side (NaN, 0: an open scan's hole) are missing, not thin:
    # a constant thickness with a region of them still changes nothing, scattered ones
    # leave the step's factor finite.
    hole = np.full(len(v), 2.5)
    hole[(v[:, 0] > 2.0) & (v[:, 1] > 0)] = np.nan
    hole[(v[:, 0] < -2.0) & (v[:, 1] > 0)] = 0.0
    assert thickness_factor(v, f, pairs, hole, 0.4, 6.0).min() > 0.99
    assert np.array_equal(thickness_factor(v, f, pairs, np.full(len(v), np.nan), 0.4, 6.0),
                          np.ones(len(pairs)))
    d = _step_diameters(v)
    d[::7], d[3::11] = np.nan, 0.0
    g = thickness_factor(v, f, pairs, d, 0.4, 6.0)
    assert np.all(np.isfinite(g)) and g.min() >= 1e-3 and g.max() <= 1.0


def test_the_option_needs_diameters_of_the_right_shape():
    v, f, _ = synthetic.torus(3.0, 1.0, 24, 12)
    z = np.zeros(len(v))
    with pytest.raises(ParameterError, match="shape diameter"):
        segment(v, f, z, z, 2, "surface", thickness=6.0)
    with pytest.raises(ParameterError, match="diameters array"):
        segment(v, f, z, z, 2, "surface", thickness=6.0, diameters=np.ones(3))
    seg = segment(v, f, z, z, 2, "surface", thickness=6.0, diameters=_step_diameters(v))
    # The torus is cut where its thickness changes (x = 0), not across the thin side.
    centre_x = v[f].mean(axis=1)[:, 0]
    thick = centre_x > 0
    agree = max(np.mean(seg.labels == thick), np.mean(seg.labels != thick))
    assert agree > 0.9


def test_pymeshlab_shape_diameter_of_a_sphere_and_a_torus_tube():
    from meshlab_spectral.meshlab.curvature import shape_diameter

    # pymeshlab's value is a length proportional to the solid's size (measured here:
    # 0.90 x the radius of a sphere, 1.6 x the radius of a torus's tube); only the
    # changes of its log are read, so the constant does not matter.
    v, f = synthetic.uv_sphere(1.0, 32, 48)
    one = np.nanmedian(shape_diameter(v, f))
    two = np.nanmedian(shape_diameter(2.0 * v, f))
    assert 0.8 < one < 1.1 and two == pytest.approx(2 * one, rel=0.01)
    thin, thick = (np.nanmedian(shape_diameter(*synthetic.torus(3.0, a, 96, 24)[:2]))
                   for a in (0.5, 1.0))
    assert 1.3 < thin / 0.5 < 2.0 and thick / thin == pytest.approx(2.0, rel=0.1)
    # Rays are cast inwards: the same sphere inside out finds no other side.
    assert np.all(np.isnan(shape_diameter(v, f[:, ::-1])))


def test_a_big_mesh_is_measured_on_a_clustered_copy():
    # Above exact_max faces the rays are cast from a vertex-clustered copy and each vertex
    # reads its nearest copy vertex: the same diameters within a few per cent where the
    # cells are small against the tube (here a tenth of its radius).
    from meshlab_spectral.meshlab.curvature import shape_diameter

    v, f, _ = synthetic.torus(3.0, 1.0, 192, 48)
    exact = shape_diameter(v, f)
    copy = shape_diameter(v, f, cell=0.1, exact_max=0)
    assert np.nanmedian(np.abs(copy - exact) / exact) < 0.05
    assert np.array_equal(shape_diameter(v, f, cell=0.1), exact)  # below exact_max: the mesh


def _two_tube_torus():
    # A torus whose tube is 2.5x thicker on the side x > 0, the change smooth (no
    # crease): u around z, v around the tube.
    _, f, ang = synthetic.torus(3.0, 1.0, 120, 32)
    u, w = ang[:, 0], ang[:, 1]
    minor = 0.7 + 0.3 * np.tanh(12 * np.cos(u))
    rr = 3.0 + minor * np.cos(w)
    return np.stack([rr * np.cos(u), rr * np.sin(u), minor * np.sin(w)], 1), f


def test_segment_meshset_measures_the_diameters_when_the_option_is_on(monkeypatch):
    import pymeshlab
    import meshlab_spectral as msp
    from meshlab_spectral.meshlab import filter as flt

    v, f = _two_tube_torus()
    calls = []
    real = flt.shape_diameter

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(flt, "shape_diameter", spy)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    msp.segment_meshset(ms, 2, preset="surface")
    assert calls == []  # off: pymeshlab's rays are not cast
    seg = msp.segment_meshset(ms, 2, preset="surface", thickness=6.0)
    assert len(calls) == 1 and calls[0]["cell"] > 0
    # (Without the option the cut is there too: the tube's curvature changes with its
    # thickness. The factor's own effect is tested on given diameters above.)
    thick = v[f].mean(axis=1)[:, 0] > 0
    assert max(np.mean(seg.labels == thick), np.mean(seg.labels != thick)) > 0.9
