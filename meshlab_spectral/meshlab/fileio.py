"""File helpers without pymeshlab: atomic writes, ``.seg`` files, header counts."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np

from ..errors import MeshError

__all__ = ["atomic_write", "write_text", "write_seg", "read_seg", "HeaderCounts", "read_header_counts",
           "diagnose_off"]


def atomic_write(path, writer, keep_suffix=True):
    """Write a file atomically: ``writer(tmp_path)`` then ``os.replace``.

    The temporary file lives in the target's folder (same file system) and
    keeps the target's extension (pymeshlab picks the format from it). On
    any error the temporary file is removed and the target is untouched.

    Parameters
    ----------
    path : str, final path.
    writer : callable(str), writes the complete file at the given path.
    keep_suffix : bool, give the temporary file the target's extension.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    suffix = os.path.splitext(path)[1] if keep_suffix else ""
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    os.close(fd)
    try:
        writer(tmp)
        # mkstemp creates 0600; give the output the usual permissions.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_text(path, text):
    """Write a text file atomically (UTF-8)."""

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write, keep_suffix=False)


def write_seg(labels, path):
    """Write a benchmark ``.seg`` file (one integer label per line, face order), atomically."""
    labels = np.asarray(labels).astype(np.int64).ravel()
    write_text(path, "\n".join(map(str, labels.tolist())) + "\n")


def read_seg(path, n_faces=None):
    """Read a ``.seg`` file into an int64 array; checks the length when ``n_faces`` is given."""
    try:
        labels = np.loadtxt(path, dtype=np.int64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise MeshError(f"segmentation {path}: cannot read ({exc})") from None
    if n_faces is not None and labels.shape[0] != n_faces:
        raise MeshError(f"segmentation {path}: {labels.shape[0]} labels for {n_faces} faces")
    return labels


@dataclass(frozen=True)
class HeaderCounts:
    """Counts declared by a mesh file's header (None when the format has none)."""

    n_vertices: int | None
    n_faces: int | None
    problem: str | None = None


def read_header_counts(path):
    """Declared vertex/face counts of an OFF or PLY file; ``None`` for other formats.

    Only the header is read (fast); ``problem`` is set when it is malformed.
    :func:`diagnose_off` scans an OFF file's data when the counts disagree with
    what pymeshlab loaded.
    """
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".off":
            return _off_counts(path)
        if ext == ".ply":
            return _ply_counts(path)
    except (OSError, UnicodeDecodeError, ValueError, IndexError):
        return HeaderCounts(None, None, "malformed header")
    return None


def _off_counts(path, scan=False):
    with open(path, "r", errors="replace") as fh:
        first = fh.readline().split("#")[0].split()
        if not first or not first[0].endswith("OFF"):
            return HeaderCounts(None, None, "not an OFF file (first line must be OFF)")
        tokens = first[1:]
        while len(tokens) < 3:
            line = fh.readline()
            if not line:
                return HeaderCounts(None, None, "truncated OFF header")
            tokens += line.split("#")[0].split()
        nv, nf = int(tokens[0]), int(tokens[1])
        if not scan:
            return HeaderCounts(nv, nf, None)
        rows = []
        while len(rows) < nv:
            line = fh.readline()
            if not line:
                return HeaderCounts(nv, nf, f"truncated: {len(rows)} of {nv} vertices")
            parts = line.split("#")[0].split()
            if parts:
                rows.append(parts[:3])
        try:
            coords = np.array(rows, dtype=np.float64) if nv else np.zeros((0, 3))
        except ValueError:
            return HeaderCounts(nv, nf, "vertex block is not numeric")
        bad = np.flatnonzero(~np.all(np.isfinite(coords), axis=1))
        if bad.size:
            return HeaderCounts(nv, nf, f"{bad.size} of {nv} vertices have NaN or inf "
                                        f"coordinates (first: {', '.join(map(str, bad[:5]))})")
        for i in range(nf):
            line = fh.readline()
            while line and not line.split("#")[0].split():
                line = fh.readline()
            if not line:
                return HeaderCounts(nv, nf, f"truncated: {i} of {nf} faces")
            parts = line.split()
            cnt = int(parts[0])
            idx = [int(q) for q in parts[1:1 + cnt]]
            if len(idx) < cnt or any(j < 0 or j >= nv for j in idx):
                return HeaderCounts(nv, nf, f"face {i} indexes missing vertices "
                                            f"({line.strip()}; valid 0..{nv - 1})")
    return HeaderCounts(nv, nf, None)


def diagnose_off(path):
    """Slow full scan of an ASCII OFF file; a description of its first problem, or None."""
    try:
        return _off_counts(path, scan=True).problem
    except (OSError, ValueError, IndexError) as exc:
        return f"malformed OFF data ({exc})"


def _ply_counts(path):
    nv = nf = None
    with open(path, "rb") as fh:
        magic = fh.readline().strip()
        if magic != b"ply":
            return HeaderCounts(None, None, "not a PLY file")
        for _ in range(10000):
            line = fh.readline()
            if not line:
                return HeaderCounts(None, None, "truncated PLY header")
            parts = line.decode("ascii", "replace").split()
            if parts[:2] == ["element", "vertex"]:
                nv = int(parts[2])
            elif parts[:2] == ["element", "face"]:
                nf = int(parts[2])
            elif parts[:1] == ["end_header"]:
                break
    return HeaderCounts(nv, nf, None)
