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

__all__ = ["ROWS_PER_BLOCK", "by_rows", "index_dtype", "compact_ids"]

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
    (k,) int64 array.
    """
    present = np.bincount(ids, minlength=n) > 0
    rank = np.cumsum(present) - 1
    return rank[ids]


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
