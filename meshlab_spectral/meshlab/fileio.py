"""File helpers without pymeshlab: atomic writes and ``.seg`` label files (mesh files: :mod:`.meshfile`)."""

from __future__ import annotations

import os
import tempfile

import numpy as np

from ..errors import MeshError

__all__ = ["atomic_write", "write_text", "write_seg", "read_seg"]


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
