"""File-name patterns of the segment layers (``{stem}_part{i}.ply``): checked, filled, and matched against other outputs (no pymeshlab)."""

from __future__ import annotations

import os
import re


_PATTERN_KEY = re.compile(r"\{([^{}]*)\}")


PATTERN_KEYS = ("i", "stem")


def check_pattern(pattern: str) -> str:
    """``Pattern`` of "Save Segment Layers": only ``{i}`` and ``{stem}`` (no format specs)."""
    keys = _PATTERN_KEY.findall(pattern)
    bad = [k for k in keys if k not in PATTERN_KEYS]
    if bad or pattern.replace("{i}", "").replace("{stem}", "").count("{") \
            or pattern.replace("{i}", "").replace("{stem}", "").count("}"):
        raise ValueError(f"only {{i}} and {{stem}} may appear in braces, got {pattern!r}")
    if "{i}" not in pattern:
        raise ValueError(f"needs {{i}} (each segment's file must differ), got {pattern!r}")
    if os.sep in pattern or (os.altsep and os.altsep in pattern):
        raise ValueError(f"must be a file name, not a path, got {pattern!r}")
    return pattern


def fill_pattern(pattern: str, i: int, stem: str) -> str:
    """The file name of segment ``i``: plain substitution, no format mini-language."""
    return pattern.replace("{i}", str(int(i))).replace("{stem}", _safe_stem(stem))


def _safe_stem(stem: str) -> str:
    return re.sub(r"[^\w.-]", "_", os.path.basename(stem)) or "mesh"


def pattern_could_write(pattern: str, stem: str, path: str) -> bool:
    """Whether ``fill_pattern(pattern, i, stem)`` is ``path`` for some segment ``i >= 0``.

    Known before the number of parts is: lets a caller refuse a collision between the
    part files and its other outputs before any work.
    """
    filled = re.escape(pattern.replace("{stem}", _safe_stem(stem))).replace(
        re.escape("{i}"), "([0-9]+)")
    match = re.fullmatch(filled, path)
    return match is not None and all(str(int(g)) == g for g in match.groups()) \
        and len(set(match.groups())) == 1
