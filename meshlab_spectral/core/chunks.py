"""Per-face arithmetic in blocks of rows (numpy only).

A per-face formula such as ``cross(v[f[:, 1]] - v[f[:, 0]], ...)`` gathers the
corners of every face at once: on a 10M-face mesh each of those (n, 3)
temporaries is 240 MB and a formula holds several. :func:`by_rows` evaluates
the formula on blocks of faces and writes each block into one output array;
every row goes through the same operations as in a single pass, so the result
is bit-identical (each row's value depends on that row only).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["ROWS_PER_BLOCK", "by_rows", "index_dtype", "compact_ids", "equal_rows",
           "entry_rows", "order_by_pairs", "slab_ids"]

#: Faces per block: 2^18 rows keep a (rows, 3, 3) float64 gather at 19 MB.
ROWS_PER_BLOCK = 1 << 18


def index_dtype(n: int) -> type:
    """The integer type of indices into ``n`` items: int32 while they fit (half the
    bytes of the per-face and per-edge index arrays kept for a whole run), else int64."""
    return np.int32 if int(n) <= np.iinfo(np.int32).max else np.int64


def compact_ids(ids: np.ndarray, n: int) -> np.ndarray:
    """``np.unique(ids, return_inverse=True)[1]`` for ids in 0..n-1, by counting:
    each id's rank among the distinct ids (0..m-1, in id order), without a sort.

    Parameters
    ----------
    ids : (k,) int array, values in 0..n-1.
    n : int

    Returns
    -------
    (k,) int array, :func:`index_dtype` of ``n`` (int32 below 2**31).
    """
    present = np.bincount(ids, minlength=n) > 0
    rank: np.ndarray = np.cumsum(present, dtype=index_dtype(n))
    rank -= 1
    return rank[ids]


#: Odd 64-bit multipliers of the row hash in :func:`equal_rows` (one per column).
_HASH_MULTIPLIERS = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9,
                     0xD6E8FEB86659FD93)


def equal_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows grouped by equality, each group in increasing row order.

    What ``np.lexsort`` over every column with the row index as the last tie-break
    gives for grouping, from one stable sort of a 64-bit hash per row. Faster where
    the rows come in no particular order (1.2M random points: 0.2 s against 1.1 s),
    slower where they come nearly sorted, which a lexsort's passes exploit (the
    sorted corner ids of a mesh's faces in file order: 0.9 s against 0.35 s). Rows with the same hash
    are compared: if two different rows ever share one, the lexsort is used, so
    the grouping is exact whatever the hash does. Equal means ``==`` per element
    (a float 0.0 equals -0.0; NaN is not expected).

    Parameters
    ----------
    rows : (n, k) int or float64 array, k <= 4.

    Returns
    -------
    order : (n,) int64 array, a permutation: equal rows are adjacent, in
        increasing index order.
    new : (n,) bool array, True where ``rows[order]`` starts a group of equal rows.
    """
    rows = np.asarray(rows)
    n, k = rows.shape
    if np.issubdtype(rows.dtype, np.floating):
        bits = (rows.astype(np.float64) + 0.0).view(np.uint64)  # + 0.0: -0.0 -> 0.0
    else:
        bits = rows.astype(np.int64).view(np.uint64)
    with np.errstate(over="ignore"):
        h = bits[:, 0] * np.uint64(_HASH_MULTIPLIERS[0])
        for j in range(1, k):
            h += bits[:, j] * np.uint64(_HASH_MULTIPLIERS[j])
    del bits
    order = np.argsort(h, kind="stable")
    h = h[order]
    ordered = rows[order]
    new = np.ones(n, bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    if np.any(new[1:] & (h[1:] == h[:-1])):  # two different rows, one hash
        order = np.lexsort((np.arange(n),) + tuple(rows[:, j] for j in range(k - 1, -1, -1)))
        ordered = rows[order]
        new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return order, new


def by_rows(formula: Callable[[slice], np.ndarray], n_rows: int,
            rows_per_block: int | None = None) -> np.ndarray:
    """``formula(slice(0, n_rows))``, evaluated one block of rows at a time.

    Parameters
    ----------
    formula : callable(rows: slice) -> (len(rows), ...) array, a row-wise formula
        (row i of the result depends on input row i only).
    n_rows : int >= 0
    rows_per_block : int >= 1, optional (:data:`ROWS_PER_BLOCK`)

    Returns
    -------
    (n_rows, ...) array, of the formula's dtype.
    """
    if rows_per_block is None:
        rows_per_block = ROWS_PER_BLOCK
    if n_rows <= rows_per_block:
        return formula(slice(0, n_rows))
    out = None
    for start in range(0, n_rows, rows_per_block):
        block = formula(slice(start, min(start + rows_per_block, n_rows)))
        if out is None:
            out = np.empty((n_rows,) + block.shape[1:], block.dtype)
        out[start:start + block.shape[0]] = block
    assert out is not None
    return out


#: Bits of the packed keys of :func:`order_by_pairs` (tests shrink it to reach its
#: bucketed and fallback paths on small arrays).
KEY_BITS = 64


def order_by_pairs(lo: np.ndarray, hi: np.ndarray, span: int) -> np.ndarray:
    """The order of rows sorted by ``(lo, hi)``, rows in their order within ties:
    ``np.lexsort((np.arange(k), hi, lo))``, shape (k,) int64; ``lo``, ``hi`` in 0..span-1.

    Each row's ``(lo, hi, row)`` is packed into one unsigned 64-bit key and the keys
    are sorted by numpy's vectorised sort (an argsort of the same keys is 5-8x slower).
    When the three do not fit in 64 bits, the rows are first grouped by the high bits of
    ``lo`` (a stable argsort of 8- or 16-bit bucket numbers, a radix sort) and each
    group's keys, holding only the low bits, are sorted alone: 29M half-edges of a
    9.6M-face mesh in 1.7 s against 2.7 s for the argsort of one int64 key per edge.
    """
    k = lo.size
    vbits = max(int(span - 1).bit_length(), 1)
    rbits = max(int(k - 1).bit_length(), 1)
    lbits = KEY_BITS - vbits - rbits  # bits of lo a key can hold
    if lbits < 0 or (int(span - 1) >> max(lbits, 0)) >= 1 << 16:
        return np.lexsort((np.arange(k), hi, lo))
    n_buckets = (int(span - 1) >> lbits) + 1
    if n_buckets == 1:
        order, counts = None, [k]
    else:
        bucket = (lo >> lbits).astype(np.uint8 if n_buckets <= 256 else np.uint16)
        order = np.argsort(bucket, kind="stable")
        counts = np.bincount(bucket, minlength=n_buckets).tolist()
        del bucket
    # The keys, a block at a time (no full-size temporaries: 8 bytes per row beside
    # the order): lo's low bits | hi | row.
    key = np.empty(k, np.uint64)
    low, shift_lo, shift_hi = np.uint64((1 << lbits) - 1), np.uint64(vbits + rbits), np.uint64(rbits)
    for start in range(0, k, ROWS_PER_BLOCK):
        stop = min(start + ROWS_PER_BLOCK, k)
        rows = np.arange(start, stop) if order is None else order[start:stop]
        block = lo[rows].astype(np.uint64)
        block &= low
        block <<= shift_lo
        block |= hi[rows].astype(np.uint64) << shift_hi
        block |= rows.astype(np.uint64)
        key[start:stop] = block
    del order
    start = 0
    for count in counts:  # bucket by bucket (their keys share the high bits of lo)
        key[start:start + count].sort()
        start += count
    key &= np.uint64((1 << rbits) - 1)
    return key.view(np.int64)  # (the rows: below 2**63)


def slab_ids(points: np.ndarray, n_slabs: int) -> np.ndarray:
    """Cut space into ``n_slabs`` slabs across the bounding box's longest axis, each
    holding about as many points, and give each point its slab.

    Slabs of a surface touch only their neighbours (a face's corners lie in one slab
    or in consecutive ones), so a piece of the surface per slab plus the faces that
    cross into it is barely larger than the slab's share (1 % at 10M faces in 10
    slabs), whatever order the points come in.

    Parameters
    ----------
    points : (n, 3) float array
    n_slabs : int, at least 1.

    Returns
    -------
    (n,) int16 array, slab ids 0..n_slabs-1 in increasing coordinate.
    """
    n = points.shape[0]
    if n_slabs <= 1 or n == 0:
        return np.zeros(n, np.int16)
    axis = int(np.argmax(np.ptp(points, axis=0)))
    coord = points[:, axis]
    ranks = (np.arange(1, n_slabs) * n) // n_slabs
    cuts = np.partition(coord, ranks)[ranks]
    return np.searchsorted(cuts, coord, side="right").astype(np.int16)


def entry_rows(indptr: np.ndarray, entries: slice | None = None) -> np.ndarray:
    """The row of each entry of a csr pattern, in ``indptr``'s dtype: the whole row array
    (``np.repeat(np.arange(n), np.diff(indptr))``), or that of the slice ``entries`` made
    without the rest (a block's rows when it is read, instead of 4 bytes held per entry).

    Parameters
    ----------
    indptr : (n_rows + 1,) int array
    entries : slice of entry positions (step 1), optional; default all.

    Returns
    -------
    (n_entries,) int array.
    """
    e0 = 0 if entries is None else entries.start
    e1 = int(indptr[-1]) if entries is None else entries.stop
    # The bounds in indptr's own type: with a Python int numpy compares in int64 and
    # converts the whole of indptr first, at every call (10M faces: 13 ms a call).
    bounds = np.array([e0, e1], dtype=indptr.dtype)
    r0 = int(np.searchsorted(indptr, bounds[0], side="right")) - 1
    r1 = int(np.searchsorted(indptr, bounds[1], side="left"))
    ends = np.minimum(indptr[r0 + 1:r1 + 1], e1)
    starts = np.maximum(indptr[r0:r1], e0)
    return np.repeat(np.arange(r0, r1, dtype=indptr.dtype), ends - starts)
