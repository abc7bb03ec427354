"""The curvature-free geometry stage: its units, and the components it links."""

import numpy as np
import pytest

from meshlab_spectral.core import geometry as geo
from meshlab_spectral.core.presets import resolve_options
from meshlab_spectral.core.repair import prepare_mesh
from meshlab_spectral.testing import synthetic


def _geometry(prep, params):
    """The geometry as a run makes it: on the working mesh scaled by ``prep.scale``."""
    return geo.mesh_geometry(prep.vertices * prep.scale, prep.faces, prep.adjacency, prep.areas,
                             params, prep.n_components)


def test_a_spheres_geometry_is_its_radius_and_convex_edges():
    # A sphere of radius 1000, scaled by the run to 2**-10 of it: its average radius is
    # the radius (in the scaled units) and no edge is concave (the two triangles of each
    # of its planar quads meet flat).
    v, f = synthetic.uv_sphere(1000.0, n_rings=40, n_around=60)
    prep = prepare_mesh(v, f, "sphere")
    assert prep.scale == 2.0 ** -10
    made = _geometry(prep, resolve_options("default", {}))
    assert made.scale == pytest.approx(1000 * prep.scale, rel=3e-3)
    assert made.theta.min() > -1e-6 and made.theta.max() > 0.05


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
    links = _geometry(prep, params).links
    speck_faces = np.arange(big_f.shape[0], f.shape[0])
    held = links.pairs[links.kind == 3]  # SPECK
    assert np.array_equal(np.unique(held[:, 1]), speck_faces)
    assert np.all(held[:, 0] < big_f.shape[0])
