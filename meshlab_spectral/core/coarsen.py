"""Graph coarsening for large meshes: solve on aggregates, project back.

Rounds of *heavy-edge matching* merge pairs of nodes that are each other's
most similar neighbour (normalised weight ``w_ij / sqrt(vol_i vol_j)``, so
aggregates stay balanced and do not grow across weak, concave edges).
The coarse graph keeps exactly the quantities a Cheeger cut needs: the
weight between two aggregates is the sum of the fine weights between them
(``P^T A P``) and an aggregate's volume is the sum of its nodes' volumes, so
the ratio of a coarse cut equals the ratio of the fine cut it projects to.
Everything is vectorised numpy / scipy.sparse: one round is O(nnz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from .chunks import ROWS_PER_BLOCK, by_rows, compact_ids, entry_rows, index_dtype
from .reprs import ShortRepr

__all__ = ["Coarsening", "aggregate_graph", "coarsen_graph", "heavy_edge_matching", "row_argmax"]


@dataclass(repr=False)
class Coarsening(ShortRepr):
    """A coarse graph and the map from fine nodes to aggregates.

    Attributes
    ----------
    groups : (n_fine,) int64 array, aggregate id of each fine node.
    adjacency : (n_coarse, n_coarse) csr_matrix, summed weights, zero diagonal.
    volume : (n_coarse,) float array, summed fine volumes.
    area : (n_coarse,) float array, summed fine areas.
    """

    groups: np.ndarray
    adjacency: sp.csr_matrix
    volume: np.ndarray
    area: np.ndarray

    def project(self, coarse_labels):
        """Fine labels from labels of the aggregates."""
        return np.asarray(coarse_labels)[self.groups]


def row_argmax(a):
    """Column of the largest entry of each row of a csr matrix (-1 on empty rows), O(nnz)."""
    a = sp.csr_matrix(a)
    n = a.shape[0]
    best = np.full(n, -1, np.int64)
    counts = np.diff(a.indptr)
    rows = np.flatnonzero(counts)
    if rows.size == 0:
        return best
    rowmax = np.maximum.reduceat(a.data, a.indptr[rows])
    row_of = entry_rows(a.indptr)
    full = np.full(n, -np.inf)
    full[rows] = rowmax
    hits = np.flatnonzero(a.data == full[row_of])
    # First hit of each row (hits are in row order).
    first = np.unique(row_of[hits], return_index=True)
    best[first[0]] = a.indices[hits[first[1]]]
    return best


def _row_argmax_of_entries(row, col, val, n):
    """:func:`row_argmax` of the matrix with entries ``(row, col, val)`` given in row
    order (a subset of a csr matrix's entries, in its order), without building it."""
    best = np.full(n, -1, col.dtype)
    if row.size == 0:
        return best
    start = np.ones(row.size, bool)
    start[1:] = row[1:] != row[:-1]
    starts = np.flatnonzero(start)
    rowmax = np.maximum.reduceat(val, starts)
    hits = np.flatnonzero(val == np.repeat(rowmax, np.diff(np.append(starts, row.size))))
    first = np.ones(hits.size, bool)
    first[1:] = row[hits[1:]] != row[hits[:-1]]
    hits = hits[first]  # the first largest entry of each row, as row_argmax takes it
    best[row[hits]] = col[hits]
    return best


def _best_of_rows(nodes, indptr, col, value, may_link, n):
    """:func:`_row_argmax_of_entries` of the entries ``may_link`` allows in rows ``nodes``
    (sorted) of a csr pattern (``indptr``, ``col`` per entry, ``value`` per entry), a
    block of rows at a time: (n,) ``col``'s dtype, -1 in the other rows."""
    best = np.full(n, -1, col.dtype)
    for s in range(0, nodes.size, ROWS_PER_BLOCK):
        sel = nodes[s:s + ROWS_PER_BLOCK]
        starts = indptr[sel]
        counts = indptr[sel + 1] - starts
        # The entries of the selected rows, in order: each row's run start..start+count.
        e = np.repeat(starts - (np.cumsum(counts) - counts), counts) + np.arange(counts.sum())
        local = np.repeat(np.arange(sel.size), counts)
        keep = may_link(np.repeat(sel, counts), col[e])
        best[sel] = _row_argmax_of_entries(local[keep], col[e][keep], value[e][keep], sel.size)
    return best


def _priorities(indptr, col, data, volume, salt):
    """Each entry's matching priority (:func:`heavy_edge_matching`), shape (nnz,)."""

    def priority(entries):
        # Per entry, in blocks (one entry per link, two per edge: on a 10M-face mesh
        # each full-size array is 240 MB); each entry's value is that of the plain
        # expression in the comments, computed by the same operations.
        r, c, w = entry_rows(indptr, entries), col[entries], data[entries]
        norm = volume[r]
        norm *= volume[c]
        np.sqrt(norm, out=norm)
        np.divide(w, norm, out=norm)  # data / sqrt(vol_row * vol_col)
        # Deterministic tie-break, symmetric in (i, j): every edge then has one
        # priority seen from both ends, so locally best edges are mutual and the
        # passes converge to a near-maximal matching even on regular meshes.
        h = np.minimum(r, c).astype(np.int64)
        h *= 2654435761
        hi = np.maximum(r, c).astype(np.int64)
        hi *= 40503
        h ^= hi
        del hi
        h %= 1000003  # ((lo * 2654435761) ^ (hi * 40503)) % 1000003
        if salt:
            h = (h * (2 * salt + 1) + 7919 * salt) % 1000003
        # Weights within 25 % of each other count as equal and the hash decides:
        # smoothly varying weights would otherwise make every node point "uphill"
        # and few choices would be mutual. Much weaker (concave) edges still lose.
        np.maximum(norm, 1e-300, out=norm)
        np.log(norm, out=norm)
        norm /= np.log(1.25)
        np.floor(norm, out=norm)
        norm += h / 1000003.0  # floor(log(max(norm, 1e-300)) / log(1.25)) + h / 1000003
        return norm

    return by_rows(priority, col.size)


def heavy_edge_matching(adjacency, volume, passes=5, area=None, max_area=None, salt=0):
    """One round of heavy-edge matching (pairs, plus leftovers joining a neighbour).

    Each pass matches the free nodes that are each other's most similar free
    neighbour; on regular meshes a single mutual pass stalls (every node's
    best neighbour points the same way), hence several passes. A node still
    free at the end joins its most similar neighbour's group, so a round
    shrinks the graph by about half.

    Parameters
    ----------
    adjacency : (n, n) csr_matrix, symmetric, zero diagonal.
    volume : (n,) float array
    passes : int, matching passes over the free nodes.
    area, max_area : (n,) float array and float, optional: no two nodes whose
        areas add up to more than ``max_area`` are merged (aggregates of nearly
        equal area: a finely meshed region does not get more of them).
    salt : int, another deterministic tie-break among edges of about equal weight
        (0: the plain one); a perturbed coarsening for :func:`coarsen_graph`'s callers.

    Returns
    -------
    groups : (n,) int array (int32 below 2**31 nodes), new node ids 0..m-1.
    """
    csr = sp.csr_matrix(adjacency)
    n = csr.shape[0]
    indptr, col = csr.indptr, csr.indices
    area = None if max_area is None else np.asarray(area)

    norm = _priorities(indptr, col, csr.data, np.asarray(volume), salt)

    def best_neighbour(may_link, nodes=None):
        """Per node, the column of its highest-priority entry among those ``may_link``
        (row, col) allows (the first of equal ones; -1 if none), a block of rows at a time.
        ``nodes`` (sorted): only these rows are read (-1 for the others), so that a pass
        over the nodes still free reads their entries only."""
        def block(rows):
            e0, e1 = int(indptr[rows.start]), int(indptr[rows.stop])
            r, c = entry_rows(indptr, slice(e0, e1)), col[e0:e1]
            keep = may_link(r, c)
            return _row_argmax_of_entries(r[keep] - rows.start, c[keep], norm[e0:e1][keep],
                                          rows.stop - rows.start)

        if nodes is None:
            return by_rows(block, n)
        return _best_of_rows(nodes, indptr, col, norm, may_link, n)

    def fits(r, c, share=1.0):
        return np.ones(r.size, bool) if max_area is None else area[r] + share * area[c] <= max_area

    idx = np.arange(n, dtype=col.dtype)  # node ids in the index dtype (int32): 4 bytes less each
    partner = np.full(n, -1, col.dtype)
    for k in range(passes):
        free = partner < 0
        # Only a free node's choice is read (and it points at a free node), so after
        # the first pass only the free nodes' rows are scanned: the same choices.
        best = best_neighbour(lambda r, c: free[r] & free[c] & fits(r, c),
                              None if k == 0 else np.flatnonzero(free))
        if not (best >= 0).any():
            break
        mutual = free & (best >= 0)
        mutual &= best[np.maximum(best, 0)] == idx
        partner[mutual] = best[mutual]
    rep = np.where(partner >= 0, np.minimum(idx, partner), idx)
    lonely = partner < 0
    if lonely.any():
        best = best_neighbour(lambda r, c: fits(r, c, 2.0), np.flatnonzero(lonely))
        join = lonely & (best >= 0) & (partner[np.maximum(best, 0)] >= 0)
        rep[join] = rep[best[join]]
    return compact_ids(rep, n)


def aggregate_graph(a, groups, m):
    """The quotient graph: weight between two groups = sum of the weights between
    their nodes (``P^T A P``), zero diagonal, sorted indices; ``groups`` are ids 0..m-1.

    Every entry of ``a`` goes to its groups' entry and the duplicates are summed
    (one sparse conversion) instead of two sparse products with the 0/1 matrix
    ``P``: 2.3x faster on the first round of a 2.4M-face graph. The sums are the
    same up to the order of their terms (the last bit of some of them).
    """
    a = sp.csr_matrix(a)
    dtype = index_dtype(max(int(m), 1))
    g: np.ndarray = np.asarray(groups).astype(dtype, copy=False)
    rows = np.repeat(g, np.diff(a.indptr))  # the group of each entry's row
    cols = g[a.indices]
    off = rows != cols  # weights inside a group leave the graph (zero diagonal)
    # Rebound, so that the full-size arrays are gone before the conversion.
    rows, cols, data = rows[off], cols[off], a.data[off]
    del off
    c = sp.csr_matrix((data, (rows, cols)), shape=(m, m))
    c.eliminate_zeros()
    return c


def coarsen_graph(adjacency, volume, area, target, max_rounds=30, equal_area=False, salt=0,
                  stop=None, start=None, total_area=None):
    """Coarsen until at most ``target`` nodes remain (or matching stalls).

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix.
    volume : (n,) float array, node volumes (weighted degree for the paper's cut).
    area : (n,) float array, face areas.
    target : int, number of aggregates to stop at.
    max_rounds : int
    equal_area : bool
        Aggregates of nearly equal area: no merge makes an aggregate larger
        than 1.5x the total area / ``target``, so the number of aggregates in a
        region follows its area, not its triangle count (faces larger than that
        stay single).
    salt : int, the matching's tie-break (:func:`heavy_edge_matching`).
    stop : int, optional, stop at this many nodes instead (the aggregate sizes still
        follow ``target``): rounds shared by several coarsenings to ``target``.
    start : Coarsening, optional, the coarsening of ``adjacency`` to go on from (then
        ``adjacency``, ``volume`` and ``area`` are ignored): these rounds continue it, as
        one call without ``stop`` would have.
    total_area : float, optional, the fine nodes' total area (with ``start``: the sum
        the first call made, so that the aggregate sizes are bit for bit the same).

    Returns
    -------
    Coarsening
    """
    if start is None:
        a = sp.csr_matrix(adjacency, dtype=np.float64)
        # No copies: the rounds rebind these, never write into them.
        groups = np.arange(a.shape[0], dtype=index_dtype(a.shape[0]))
        vol = np.asarray(volume, np.float64)
        ar = np.asarray(area, np.float64)
    else:
        a, groups, vol, ar = start.adjacency, start.groups, start.volume, start.area
    total = float(ar.sum()) if total_area is None else float(total_area)
    stop = target if stop is None else stop
    for _ in range(max_rounds):
        m_now = a.shape[0]
        if m_now <= stop:
            break
        g = heavy_edge_matching(a, vol, area=ar, salt=salt,
                                max_area=1.5 * total / target if equal_area else None)
        m = int(g.max()) + 1
        if m > 0.95 * m_now:  # matching stalled
            break
        a = aggregate_graph(a, g, m)
        vol = np.asarray(np.bincount(g, weights=vol, minlength=m), np.float64)
        ar = np.asarray(np.bincount(g, weights=ar, minlength=m), np.float64)
        groups = g[groups]
    return Coarsening(groups=groups, adjacency=a, volume=vol, area=ar)
