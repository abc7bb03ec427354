import os
import subprocess
import sys

import numpy as np
import pytest

from meshlab_spectral.testing import synthetic

DATA = os.path.join(os.path.dirname(__file__), "..", "meshlab_spectral", "data")


@pytest.fixture(scope="session")
def sample_path():
    return os.path.join(DATA, "human.ply")


@pytest.fixture(scope="session")
def chain():
    """Three spheres joined by two thin necks."""
    return synthetic.sphere_chain(3)


_STAR = """
import sys, pymeshlab
cap = lambda ax: ("(sqrt((" + ("y" if ax != "y" else "x") + ")^2+z^2+(max(abs(" + ax + ")-2.2,0))^2)-0.3)")
ms = pymeshlab.MeshSet()
ms.create_implicit_surface(expr="min(sqrt(x^2+y^2+z^2)-1, min(" + cap("x") + ", " + cap("y") + "))",
                           minx=-3, miny=-3, minz=-1.2, maxx=3, maxy=3, maxz=1.2, voxelsize=0.06)
ms.meshing_remove_null_faces()
ms.meshing_isotropic_explicit_remeshing(iterations=6, targetlen=pymeshlab.PercentageValue(1.2))
ms.save_current_mesh(sys.argv[1])
"""


@pytest.fixture(scope="session")
def star_path(tmp_path_factory):
    """A sphere with four capsule arms (sharp concave creases), remeshed by pymeshlab.

    Made in a subprocess: pymeshlab's isotropic remeshing reads uninitialised
    memory (valgrind), which the test process should not share.
    """
    path = str(tmp_path_factory.mktemp("star") / "star.ply")
    subprocess.run([sys.executable, "-c", _STAR, path], check=True, timeout=300)
    return path


def face_centers(v, f):
    return np.asarray(v)[np.asarray(f)].mean(axis=1)


def hue_matches(png, rgb, tol=0.025):
    """Coloured pixels of a picture whose hue is the hue of ``rgb`` (0..255).

    Renderers shade and tone-map colours (polyscope's materials), so only the
    hue of a segment colour survives reliably.
    """
    import colorsys

    import matplotlib.colors
    import matplotlib.image

    img = matplotlib.image.imread(str(png))[:, :, :3].reshape(-1, 3).astype(float)
    hsv = matplotlib.colors.rgb_to_hsv(img)
    h0 = colorsys.rgb_to_hsv(*(np.asarray(rgb, float) / 255.0))[0]
    dh = np.abs(hsv[:, 0] - h0)
    dh = np.minimum(dh, 1 - dh)
    return int(((dh < tol) & (hsv[:, 1] > 0.25) & (hsv[:, 2] > 0.2)).sum())
