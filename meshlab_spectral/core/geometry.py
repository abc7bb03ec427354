"""The working mesh's geometry that no curvature enters: the stage after the checks.

The mesh's average radius, the links of the dual graph (manifold edges, and the
fans, nearby components and specks of a real-world mesh) and each link's
dihedral angle depend only on the working mesh and the preset. A host can
therefore compute them while its curvature filter runs:
:func:`~meshlab_spectral.meshlab.filter.segment_meshset` with ``threads`` other
than 1 does, beside pymeshlab's filter (which releases the GIL), and hands the
result to :func:`~.segmentation.segment_prepared`; the labels are the same
either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dual_graph as dg
from . import shape_index as shp
from .reprs import ShortRepr

__all__ = ["MeshGeometry", "mesh_geometry", "prepared_geometry"]


def _key(params):
    """The options the geometry depends on (a geometry made with others is refused)."""
    return (bool(params["link_components"]), float(params["proximity"]),
            float(params["speck_fraction"]), bool(params["concavity"] or params["sharp_angle"]))


@dataclass(eq=False, repr=False)
class MeshGeometry(ShortRepr):
    """Curvature-independent geometry of the scaled working mesh, for one run.

    Attributes
    ----------
    scale : float, the average radius (:func:`~.shape_index.mesh_scale`), scaled mesh units.
    links : FaceLinks, the face pairs the similarity graph connects (None once released).
    theta : (n_links,) float64 array of signed dihedral angles (radians), or None when
        the preset reads none (no concavity factor, no sharp creases).
    n_faces : int, the working mesh's face count.
    key : tuple, the options it was made with.
    """

    scale: float
    links: dg.FaceLinks | None
    theta: np.ndarray | None
    n_faces: int
    key: tuple

    def fits(self, n_faces: int, params: dict) -> bool:
        """Whether this geometry belongs to a mesh of ``n_faces`` faces run with ``params``
        and is still whole (not released by a run)."""
        return self.links is not None and self.n_faces == n_faces and self.key == _key(params)

    def release(self) -> None:
        """Drop the per-link arrays once the graph is built: they live on in its
        matrices, and a host holding this object (it computed it beside its curvature
        filter) would otherwise keep ~40 bytes per face alive through the cuts."""
        self.links = None
        self.theta = None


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
    return MeshGeometry(scale=scale, links=links, theta=theta, n_faces=int(f.shape[0]),
                        key=_key(params))


def prepared_geometry(prep, params) -> MeshGeometry:
    """:func:`mesh_geometry` of a :class:`~.repair.PreparedMesh` (scaled as the run scales it)."""
    v = prep.vertices * prep.scale
    return mesh_geometry(v, prep.faces, prep.adjacency, prep.areas, params, prep.n_components)

