"""File helpers without pymeshlab: atomic writes and ``.seg`` label files (mesh files: :mod:`.meshfile`)."""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from ..errors import MeshError

__all__ = ["atomic_write", "atomic_move", "write_text", "write_seg", "read_seg", "temp_prefix",
           "remove_stale_temporaries"]


def temp_prefix(path):
    """Prefix of this process's temporary files for ``path``: ``.{name}.tmp-{pid}-``.

    The writer's pid in the name lets a later writer of the same target tell
    leftovers of a killed process from another process's write in progress.
    """
    return f".{os.path.basename(path)}.tmp-{os.getpid()}-"


def remove_stale_temporaries(path):
    """Delete temporary files of ``path`` left by writers that no longer run.

    Returns
    -------
    list of str, the files removed.
    """
    folder = os.path.dirname(os.path.abspath(path))
    head = f".{os.path.basename(path)}.tmp-"
    removed: list = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        if not name.startswith(head):
            continue
        pid = name[len(head):].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                target = os.path.join(folder, name)
                if os.path.isdir(target):
                    shutil.rmtree(target)
                else:
                    os.remove(target)
                removed.append(target)
            except OSError:
                pass
    return removed


def _alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _publish(tmp, path, overwrite):
    """Give ``tmp`` the usual permissions and move it to ``path`` atomically."""
    # mkstemp creates 0600; give the output the usual permissions.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    if overwrite:
        os.replace(tmp, path)
        return
    # No-clobber and atomic: link fails if the target appeared in the meantime.
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path} exists; pass --overwrite (overwrite=True) to replace it") \
            from None
    os.remove(tmp)


def atomic_write(path, writer, keep_suffix=True, overwrite=True):
    """Write a file atomically: ``writer(tmp_path)`` then rename onto ``path``.

    The temporary file lives in the target's folder (same file system), is
    named by :func:`temp_prefix` and keeps the target's extension (pymeshlab
    picks the format from it). On any error the temporary file is removed
    and the target is untouched; temporaries of the same target left by a
    killed writer are removed first. The folder is created if missing.

    Parameters
    ----------
    path : str, final path.
    writer : callable(str), writes the complete file at the given path.
    keep_suffix : bool, give the temporary file the target's extension.
    overwrite : bool, replace an existing target (else FileExistsError, atomically).
    """
    path = os.path.abspath(os.fspath(path))
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    remove_stale_temporaries(path)
    suffix = os.path.splitext(path)[1] if keep_suffix else ""
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path), suffix=suffix, dir=folder)
    os.close(fd)
    try:
        writer(tmp)
        _publish(tmp, path, overwrite)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def atomic_move(src, path, overwrite=True):
    """Move a finished file to ``path`` atomically, also across file systems."""
    path = os.path.abspath(os.fspath(path))
    try:
        if os.stat(src).st_dev == os.stat(os.path.dirname(path)).st_dev:
            _publish(src, path, overwrite)
            return
    except FileNotFoundError:
        pass

    def copy(tmp):
        shutil.copyfile(src, tmp)

    atomic_write(path, copy, keep_suffix=False, overwrite=overwrite)
    os.remove(src)


def write_text(path, text, overwrite=True):
    """Write a text file atomically (UTF-8)."""

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write, keep_suffix=False, overwrite=overwrite)


def write_seg(labels, path, overwrite=True):
    """Write a benchmark ``.seg`` file (one integer label per line, face order), atomically."""
    labels = np.asarray(labels).astype(np.int64).ravel()
    write_text(path, "\n".join(map(str, labels.tolist())) + "\n", overwrite=overwrite)


def read_seg(path, n_faces=None):
    """Read a ``.seg`` file into an int64 array; checks the length when ``n_faces`` is given."""
    try:
        labels = np.loadtxt(path, dtype=np.int64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise MeshError(f"segmentation {path}: cannot read ({exc})") from None
    if n_faces is not None and labels.shape[0] != n_faces:
        raise MeshError(f"segmentation {path}: {labels.shape[0]} labels for {n_faces} faces")
    return labels
