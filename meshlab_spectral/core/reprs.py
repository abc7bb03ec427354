"""Short ``repr`` for result objects that hold per-face arrays.

A dataclass's own ``repr`` prints every array in full: ``print(segmentation)`` was 60 kB for
a 9,408-face mesh. :class:`ShortRepr` prints arrays and sparse matrices by shape and type,
long lists by length, and everything else as usual.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["ShortRepr", "short_value"]

#: Lists and tuples longer than this print as their length.
_MAX_ITEMS = 8
#: Any other value whose repr is longer than this is cut.
_MAX_CHARS = 120


def short_value(value) -> str:
    """A one-line description of ``value``, never much longer than ``_MAX_CHARS``."""
    if isinstance(value, ShortRepr):
        return repr(value)  # short already; cutting it would hide its fields
    if isinstance(value, np.ndarray):
        return f"array(shape={value.shape}, dtype={value.dtype})"
    if hasattr(value, "nnz") and hasattr(value, "shape"):  # scipy.sparse
        return f"<{type(value).__name__} {value.shape[0]}x{value.shape[1]}, {value.nnz} stored>"
    if isinstance(value, (list, tuple)) and len(value) > _MAX_ITEMS:
        return f"<{type(value).__name__} of {len(value)} items>"
    if isinstance(value, dict) and len(value) > _MAX_ITEMS:
        return f"<dict of {len(value)} items>"
    text = repr(value)
    return text if len(text) <= _MAX_CHARS else text[:_MAX_CHARS - 3] + "..."


class ShortRepr:
    """Mixin for dataclasses declared with ``repr=False``: fields by :func:`short_value`."""

    def __repr__(self) -> str:
        fields = ", ".join(f"{f.name}={short_value(getattr(self, f.name))}"
                           for f in dataclasses.fields(self) if f.repr)  # type: ignore[arg-type]
        return f"{type(self).__name__}({fields})"
