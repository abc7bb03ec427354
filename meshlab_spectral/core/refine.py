"""Boundary clean-up after the recursion: greedy cut smoothing and fragment merging.

``refine_boundaries`` moves a boundary face to the neighbouring segment it is
most strongly attached to (sum of similarity weights to each segment) when
that beats its own segment, a few rounds at a time, never two adjacent faces
in one round. With concavity-aware weights this slides a cut onto the
nearest concave edge loop and removes jagged steps; every move lowers the
total cut weight. ``merge_fragments``
then makes every segment connected and absorbs parts smaller than a
fraction of the mesh into the neighbour they share most weight with.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .chunks import entry_rows
from .coarsen import row_argmax
from .hierarchy import canonical_labels

__all__ = ["label_affinity", "refine_boundaries", "merge_fragments"]


def label_affinity(adjacency, labels, n_labels):
    """Weight from faces to every segment, as a sparse (n_rows, n_labels) matrix.

    ``adjacency`` is (n_rows, n_faces): the whole matrix, or some of its rows.
    """
    n = labels.size
    # Built as rows of one entry each (the matrix a (row, label) conversion makes, without
    # its int64 triples: on 2.4M faces 115 MB of temporaries).
    rows = np.arange(n + 1, dtype=np.int32)
    onehot = sp.csr_matrix((np.ones(n), np.asarray(labels, np.int32), rows), shape=(n, n_labels))
    return (sp.csr_matrix(adjacency) @ onehot).tocsr()


def refine_boundaries(adjacency, labels, rounds=3):
    """Greedy boundary smoothing that never increases the cut weight.

    Each pass finds the faces more strongly attached (summed similarity) to a
    neighbouring segment than to their own, and moves an independent set of
    them: a face waits when a neighbour with a larger gain (ties: the smaller
    index) also wants to move. The gain of a face depends only on its
    neighbours' labels, which do not change in that pass, so every move lowers
    the cut by exactly its gain. A move that would empty a segment is not made.

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix.
    labels : (n,) int array, 0..k-1.
    rounds : int, passes.

    Returns
    -------
    (n,) int64 array.
    """
    lab = np.asarray(labels, np.int64).copy()
    k = int(lab.max()) + 1 if lab.size else 0
    if k < 2:
        return lab
    a = sp.csr_matrix(adjacency)
    n = lab.size
    # Each entry's row and column (the matrix's own column array, no copy of its values)
    # and the labels in 4 bytes: the per-entry gathers below are the stage's peak.
    row, col = entry_rows(a.indptr), a.indices
    for _ in range(int(rounds)):
        # Only a face with a neighbour in another segment can move: the affinities of
        # those rows alone (row slices of A, so each sum is taken in the same order as
        # over the whole matrix) give the same moves at the cost of the boundary.
        lab_small = lab.astype(np.int32)
        on_boundary = np.zeros(n, bool)
        on_boundary[row[lab_small[row] != lab_small[col]]] = True
        del lab_small
        boundary = np.flatnonzero(on_boundary)
        if boundary.size == 0:
            break
        aff = label_affinity(a[boundary], lab, k)  # (boundary faces, k)
        own = np.asarray(aff[np.arange(boundary.size), lab[boundary]]).ravel()
        coo = aff.tocoo()
        other = coo.col != lab[boundary[coo.row]]
        if not other.any():
            break
        rows, cols, vals = coo.row[other], coo.col[other], coo.data[other]
        order = np.lexsort((cols, vals, rows))  # per row, the largest value last
        rows, cols, vals = rows[order], cols[order], vals[order]
        last = np.flatnonzero(np.append(rows[1:] != rows[:-1], True))
        cand_rows, cand_cols, cand_vals = rows[last], cols[last], vals[last]
        gain = cand_vals - own[cand_rows]
        cand_rows = boundary[cand_rows]  # local rows -> faces (boundary is sorted)
        move = gain > 0
        if not move.any():
            break
        cand_rows, cand_cols, gain = cand_rows[move], cand_cols[move], gain[move]
        # Independent set: no two adjacent faces move in one pass.
        priority = np.full(n, -np.inf)
        priority[cand_rows] = gain
        moving = np.zeros(n, bool)
        moving[cand_rows] = True  # (where the priority is finite)
        both = moving[row] & moving[col]
        r, c = row[both], col[both]
        beaten = (priority[c] > priority[r]) | ((priority[c] == priority[r]) & (c < r))
        waits = np.zeros(n, bool)
        waits[r[beaten]] = True
        go = ~waits[cand_rows]
        cand_rows, cand_cols = cand_rows[go], cand_cols[go]
        # Move only faces whose segment keeps other faces: no segment vanishes.
        sizes = np.bincount(lab, minlength=k)
        leaving = np.bincount(lab[cand_rows], minlength=k)
        ok = sizes[lab[cand_rows]] > leaving[lab[cand_rows]]
        if not ok.any():
            break
        lab[cand_rows[ok]] = cand_cols[ok]
    return lab


def merge_fragments(adjacency, labels, area, min_fraction=0.0):
    """Make every segment connected and merge small pieces into neighbours.

    Each segment keeps its largest connected piece (by area); other pieces,
    and whole segments smaller than ``min_fraction`` of the total area, join
    the adjacent segment they share the most similarity weight with.

    Parameters
    ----------
    adjacency : (n, n) sparse similarity matrix.
    labels : (n,) int array
    area : (n,) float array
    min_fraction : float in [0, 1)

    Returns
    -------
    (n,) int64 array, canonical labels (0..k'-1, k' <= k).
    """
    a = sp.csr_matrix(adjacency)
    lab = np.asarray(labels, np.int64).copy()
    area = np.asarray(area, np.float64)
    total = area.sum()
    # Each link once (its two ends), for every pass; the entries' rows are made again
    # where a pass needs them, so they are not held while the pieces are found.
    row, col = entry_rows(a.indptr), a.indices
    upper = row < col
    row_up, col_up = row[upper], col[upper]
    del upper, row
    # Terminates: every pass moves at least one small piece into the label of
    # an adjacent piece, so the number of pieces drops by one or more (at most
    # n passes; chains of small pieces may need that many, hence no cap).
    while True:
        # Pieces = connected components of the graph restricted to same-label
        # links: each link once, no weights (components depend on the structure
        # only, and number each piece by its lowest face either way).
        lab_small = lab.astype(np.int32)  # (per-link gathers in 4 bytes)
        keep = lab_small[row_up] == lab_small[col_up]
        # float64 values: what connected_components would convert them to.
        g = sp.csr_matrix((np.ones(int(keep.sum())), (row_up[keep], col_up[keep])),
                          shape=a.shape)
        del keep
        n_pieces, piece = connected_components(g, directed=False)
        del g
        piece_area = np.bincount(piece, weights=area, minlength=n_pieces)
        piece_label = np.zeros(n_pieces, np.int64)
        piece_label[piece] = lab
        # The largest piece of each label is its main piece.
        order = np.lexsort((-piece_area, piece_label))
        first = np.append(True, piece_label[order][1:] != piece_label[order][:-1])
        main = np.zeros(n_pieces, bool)
        main[order[first]] = True
        small = (~main) | (piece_area < min_fraction * total)
        if not small.any():
            break
        # Weight between pieces; a small piece goes to its strongest neighbour
        # piece (the smallest pieces first, one batch per pass).
        row = entry_rows(a.indptr)
        across = lab_small[row] != lab_small[col]
        pw = sp.csr_matrix((a.data[across], (piece[row[across]], piece[col[across]])),
                           shape=(n_pieces, n_pieces))
        del row, across
        has_nb = np.diff(pw.indptr) > 0
        cand = np.flatnonzero(small & has_nb)
        if cand.size == 0:
            break
        best = row_argmax(pw)
        # Pieces whose strongest neighbour stays put move now; chains of small
        # pieces resolve over the next passes (the smallest one moves if all wait).
        go = cand[~small[best[cand]]]
        if go.size == 0:
            go = cand[[int(np.argmin(piece_area[cand]))]]
        target_label = piece_label.copy()
        target_label[go] = piece_label[best[go]]
        lab = target_label[piece]
    return canonical_labels(lab)

