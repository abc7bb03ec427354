"""The working mesh's geometry that no curvature enters: the stage after the checks.

The mesh's average radius, the links of the dual graph (manifold edges, and the
fans, nearby components and specks of a real-world mesh) and each link's
dihedral angle depend only on the working mesh and the preset, never on the
curvatures; the face centroids are gathered once for all three.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dual_graph as dg
from . import shape_index as shp
from .reprs import ShortRepr

__all__ = ["MeshGeometry", "mesh_geometry"]


@dataclass(frozen=True, repr=False)
class MeshGeometry(ShortRepr):
    """Curvature-independent geometry of the scaled working mesh.

    Attributes
    ----------
    scale : float, the average radius (:func:`~.shape_index.mesh_scale`), scaled mesh units.
    links : FaceLinks, the face pairs the similarity graph connects.
    theta : (n_links,) float64 array of signed dihedral angles (radians), or None when
        the preset reads none (no concavity factor, no sharp creases).
    """

    scale: float
    links: dg.FaceLinks
    theta: np.ndarray | None


def mesh_geometry(v, f, adj, areas, params, n_components=0) -> MeshGeometry:
    """:class:`MeshGeometry` of the scaled working mesh ``v``, ``f`` (adjacency ``adj``,
    face areas ``areas``, ``n_components`` components across manifold edges if known,
    else 0) for the resolved options ``params``."""
    # The centroids once for all three readers (one gather of every face's corners,
    # which on a mesh whose vertices are numbered far from its faces is most of the cost).
    centers = shp.face_centers(v, f)
    scale = shp.mesh_scale(v, f, areas, centers=centers)
    if params["link_components"]:
        links = dg.face_links(v, f, adj, areas, proximity=params["proximity"],
                              speck_fraction=params["speck_fraction"], scale=scale,
                              centers=centers, n_components=n_components)
    else:
        links = dg.manifold_links(v, adj)
    theta = (dg.dihedral_angles(v, f, links, centers=centers)
             if params["concavity"] or params["sharp_angle"] else None)
    return MeshGeometry(scale=scale, links=links, theta=theta)

