"""The curvature-free geometry stage, and computing it beside pymeshlab's filter."""

import threading

import numpy as np
import pymeshlab
import pytest

from meshlab_spectral import MeshError, ParameterError
from meshlab_spectral.core import geometry as geo
from meshlab_spectral.core.presets import resolve_options
from meshlab_spectral.core.repair import prepare_mesh
from meshlab_spectral.core.segmentation import segment_prepared
from meshlab_spectral.meshlab import filter as flt
from meshlab_spectral.testing import synthetic


def _levels(seg):
    return [seg.labels_at(k) for k in range(1, seg.n_segments + 1)]


def test_geometry_beside_the_filter_gives_the_same_labels(sample_path, monkeypatch):
    alone = flt.segment_meshset(sample_path, 8, threads=1)

    seen = {}
    real_filter, real_geometry, real_segment = (flt._pymeshlab_curvatures,
                                                geo.prepared_geometry, flt.segment_prepared)

    def filter_spy(*a, **k):
        seen["filter"] = threading.get_ident()
        return real_filter(*a, **k)

    def geometry_spy(*a, **k):
        seen["geometry"] = threading.get_ident()
        return real_geometry(*a, **k)

    def segment_spy(*a, **k):
        seen["handed"] = k.get("geometry")
        return real_segment(*a, **k)

    monkeypatch.setattr(flt, "_pymeshlab_curvatures", filter_spy)
    monkeypatch.setattr(geo, "prepared_geometry", geometry_spy)
    monkeypatch.setattr(flt, "segment_prepared", segment_spy)
    beside = flt.segment_meshset(sample_path, 8, threads=2)
    # The filter ran on another thread than the caller's, which made the geometry and
    # handed it to the run (used up there: its per-link arrays released).
    assert seen["geometry"] == threading.get_ident() != seen["filter"]
    assert isinstance(seen["handed"], geo.MeshGeometry) and seen["handed"].links is None
    assert np.array_equal(beside.labels, alone.labels)
    assert all(np.array_equal(a, b) for a, b in zip(_levels(beside), _levels(alone)))
    assert np.array_equal(beside.shape_index, alone.shape_index, equal_nan=True)

    seen.clear()
    flt.segment_meshset(sample_path, 8, threads=1)
    assert seen["filter"] == threading.get_ident() and "geometry" not in seen  # one thread


def test_a_geometry_for_other_options_or_used_once_is_refused(chain):
    v, f, _ = chain
    prep = prepare_mesh(v, f, "chain")
    k = np.zeros(prep.vertices.shape[0])
    params = resolve_options("default", {})
    made = geo.prepared_geometry(prep, params)
    assert made.theta is not None and made.links.pairs.shape[0] == prep.adjacency.pairs.shape[0]
    with_it = segment_prepared(prep, k, k, 3, geometry=made)
    assert np.array_equal(with_it.labels, segment_prepared(prep, k, k, 3).labels)
    with pytest.raises(ParameterError, match="used by a run already"):
        segment_prepared(prep, k, k, 3, geometry=made)
    no_concavity = geo.prepared_geometry(prep, resolve_options("default", {"concavity": 0.0}))
    assert no_concavity.theta is None
    with pytest.raises(ParameterError, match="other options"):
        segment_prepared(prep, k, k, 3, geometry=no_concavity)
    other = prepare_mesh(v, f[:-2], "chain minus two faces")
    with pytest.raises(ParameterError, match="another mesh"):
        segment_prepared(prep, k, k, 3, geometry=geo.prepared_geometry(other, params))


def test_geometry_is_in_the_units_of_the_scaled_working_mesh():
    # A sphere of radius 1000: the run works on it scaled by 2**-10, where its average
    # radius is 1000 * 2**-10 and no edge is concave (the two triangles of each of its
    # planar quads meet flat).
    v, f = synthetic.uv_sphere(1000.0, n_rings=40, n_around=60)
    prep = prepare_mesh(v, f, "sphere")
    assert prep.scale == 2.0 ** -10
    made = geo.prepared_geometry(prep, resolve_options("default", {}))
    assert made.scale == pytest.approx(1000 * prep.scale, rel=3e-3)
    assert made.theta.min() > -1e-6 and made.theta.max() > 0.05


def test_a_filter_error_in_its_thread_is_the_callers_error():
    tet = pymeshlab.Mesh(np.eye(3, 3).tolist() + [[0.0, 0.0, 0.0]],
                         np.array([[3, 1, 0], [3, 0, 2], [3, 2, 1], [0, 1, 2]], np.int32))
    with pytest.raises(MeshError, match="fewer than 50 faces"):
        flt.segment_meshset(tet, 2, curvature_method="sdqf", threads=2)


def test_components_are_counted_once_and_a_speck_is_still_held():
    # A sphere and, far off, a small one (0.25 % of the area): two components, counted by
    # the orientation step; the geometry then links every face of the speck to the big one.
    big_v, big_f = synthetic.uv_sphere(1.0, n_rings=30, n_around=40)
    small_v, small_f = synthetic.uv_sphere(0.05, n_rings=8, n_around=10)
    v = np.vstack([big_v, small_v + [5.0, 0.0, 0.0]])
    f = np.vstack([big_f, small_f + big_v.shape[0]])
    params = resolve_options("default", {})
    assert prepare_mesh(big_v, big_f, "one sphere").n_components == 1
    prep = prepare_mesh(v, f, "sphere and speck")
    assert prep.n_components == 2
    links = geo.prepared_geometry(prep, params).links
    speck_faces = np.arange(big_f.shape[0], f.shape[0])
    held = links.pairs[links.kind == 3]  # SPECK
    assert np.array_equal(np.unique(held[:, 1]), speck_faces)
    assert np.all(held[:, 0] < big_f.shape[0])
