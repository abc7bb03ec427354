"""Step 3 of the working copy: one consistent orientation per component (numpy/scipy only).

Faces are flipped so that each connected component is consistently oriented
(neighbours walk their shared edge in opposite directions; the flips come from
a breadth-first tree of each component, by pointer jumping); a closed
component is then turned outward (positive signed volume), an open one keeps
the orientation of most of its input area. Used by :func:`.repair.prepare_mesh`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .chunks import by_rows

__all__ = ["orient_faces"]


def orient_faces(v, f, adj, areas0):
    """Flip faces to a consistent orientation per component (the module doc).

    Parameters
    ----------
    v : (n_vertices, 3) float array
    f : (n_faces, 3) int array
    adj : FaceAdjacency of ``f`` (from :func:`~.dual_graph.face_adjacency`, with its
        ``same_direction``).
    areas0 : (n_faces,) float array, the areas of ``f``.

    Returns
    -------
    faces : (n_faces, 3) int array, ``f`` itself when no face flips.
    flipped : (n_faces,) bool array.
    notes : list of str.
    n_components : int, the connected components of the manifold links.
    """
    n = f.shape[0]
    p = adj.pairs
    # Consistent neighbours walk the shared edge in opposite directions (face_adjacency
    # read it off the half-edges it sorted).
    same = adj.same_direction
    # One entry per link is enough: undirected components also follow each link backwards
    # (scipy reads the transpose itself), so the symmetric matrix (twice the entries) is not
    # built for this (1.1 s of the working copy at 10M faces).
    one_way = sp.csr_matrix((np.ones(p.shape[0], np.int8), (p[:, 0], p[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(one_way, directed=False)
    notes = []
    flip = np.zeros(n, bool)
    if same.any():
        rows = np.concatenate([p[:, 0], p[:, 1]])
        cols = np.concatenate([p[:, 1], p[:, 0]])
        flip = _parity_flips(n, rows, cols, np.concatenate([same, same]), comp, n_comp)
        bad = (flip[p[:, 0]] ^ flip[p[:, 1]]) != same
        if bad.any():
            notes.append(f"{int(bad.sum())} edges cannot be oriented consistently (a "
                         "Moebius-like component): orientation stays partly inconsistent there")
    if flip.any():  # (np.where would copy every face for nothing on a consistent mesh)
        f = np.where(flip[:, None], f[:, ::-1], f)
    # Whole components: closed ones outward, open ones as most of their input area was.
    is_open = np.bincount(comp[adj.boundary_faces], minlength=n_comp) > 0

    def signed_volume(rows):
        tri = v[f[rows]]
        return np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0

    signed = by_rows(signed_volume, n)
    volume = np.bincount(comp, weights=signed, minlength=n_comp)
    flipped_area = np.bincount(comp, weights=areas0 * flip, minlength=n_comp)
    comp_area = np.bincount(comp, weights=areas0, minlength=n_comp)
    reverse = np.where(is_open, flipped_area > 0.5 * comp_area, volume < 0)
    f = np.where(reverse[comp][:, None], f[:, ::-1], f) if reverse.any() else f
    flipped = flip ^ reverse[comp]
    if flipped.any():
        inward = int((~is_open & (volume < 0)).sum())
        notes.append(f"{int(flipped.sum())} faces flipped to a consistent orientation"
                     + (f" ({inward} closed component(s) were inside out)" if inward else ""))
    return f, flipped, notes, int(n_comp)


def _parity_flips(n, rows, cols, same, comp, n_comp):
    """flip[j] = flip[parent] XOR same(parent, j) along a BFS tree of each component,
    by pointer jumping (O(n log depth), vectorised)."""
    from scipy.sparse.csgraph import breadth_first_order

    g = sp.csr_matrix((same.astype(np.int8) + 1, (rows, cols)), shape=(n, n))  # +1: keep zeros
    parent = np.arange(n)
    roots = np.unique(comp, return_index=True)[1]
    for r in roots:
        _, pred = breadth_first_order(g, int(r), directed=False, return_predecessors=True)
        hit = pred >= 0
        parent[hit] = pred[hit]
    par = np.asarray(g[parent, np.arange(n)]).ravel().astype(np.int8) - 1
    par[parent == np.arange(n)] = 0
    par = par.astype(bool)
    anc = parent.copy()
    while True:
        up = anc[anc]
        if np.array_equal(up, anc):
            break
        par = par ^ par[anc]
        anc = up
    return par
