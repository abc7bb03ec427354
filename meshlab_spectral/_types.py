"""Type aliases of the public API (for annotations only; nothing imports this at run time).

``from __future__ import annotations`` keeps every annotation a string, so
modules import these names under ``typing.TYPE_CHECKING`` and pay nothing.
"""

from __future__ import annotations

import os
from typing import Callable, Union

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

#: A file system path as users give it.
PathLike = Union[str, "os.PathLike[str]"]
#: ``progress(n_done, n_total)``: called as work advances.
Progress = Callable[[int, int], object]
#: A square sparse similarity matrix (any scipy sparse format).
SparseMatrix = Union[sp.spmatrix, sp.sparray]
#: Integer labels, one per face.
Labels = NDArray[np.int64]
#: float64 arrays.
Floats = NDArray[np.float64]

__all__ = ["ArrayLike", "NDArray", "PathLike", "Progress", "SparseMatrix", "Labels", "Floats"]
