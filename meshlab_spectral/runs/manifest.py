"""The files a batch keeps in its output folder: the manifest (what was done, with what, and what it wrote), its lock, and the task key that says whether an input must be redone.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
from dataclasses import dataclass, field

from ..errors import ParameterError
from ..meshlab import fileio

__all__ = ["MANIFEST", "LOCK", "Manifest", "task_key", "read_manifest", "load_manifest", "BatchLock"]


MANIFEST = "manifest.jsonl"


LOCK = ".meshlab-spectral.lock"


def _inside(path, folder):
    return os.path.commonpath([path, folder]) == folder


def _file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def task_key(path, params):
    """SHA-256 of the file's content, the parameters and the package version."""
    from .. import __version__

    blob = json.dumps({"params": params, "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256((_file_digest(path) + blob).encode()).hexdigest()


@dataclass
class Manifest:
    """The folded manifest: last record per input, and what could not be read."""

    entries: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)


def read_manifest(out_dir):
    """Fold ``OUT/manifest.jsonl`` into its last record per input.

    Raises
    ------
    ParameterError when the manifest exists but is not a readable file.
    """
    out_dir = os.path.abspath(out_dir)
    path = os.path.join(out_dir, MANIFEST)
    man = Manifest()
    if not os.path.lexists(path):
        return man
    if os.path.islink(path):
        raise ParameterError(f"{path} is a symbolic link; the batch keeps its manifest as a "
                             "plain file: remove the link")
    if not os.path.isfile(path):
        raise ParameterError(f"{path} is not a file; move it away to start a new manifest")
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.readlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read the manifest ({exc})") from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            man.problems.append(f"{MANIFEST} line {i}: not JSON (a write cut short?), ignored")
            continue
        if not (isinstance(rec, dict) and isinstance(rec.get("input"), str)
                and rec.get("status") in ("done", "failed")):
            man.problems.append(f"{MANIFEST} line {i}: not a mesh record, ignored")
            continue
        why = _foreign(rec, out_dir)
        if why:
            man.problems.append(f"{MANIFEST} line {i}: {why}; not written by a batch into this "
                                f"folder, ignored (and dropped when the manifest is compacted)")
            continue
        man.entries[rec["input"]] = rec
    return man


def _foreign(rec, out_dir):
    """Why a record cannot be one this batch wrote into ``out_dir`` ('' if it can be).

    A batch writes only inside OUT and records the absolute path of the input it read: a
    record with an output elsewhere (a hand edit pointing at another input would make the
    batch skip that input as "produced") or without its source is not one of its records.
    """
    source = rec.get("source")
    if not (isinstance(source, str) and os.path.isabs(source)):
        return "no absolute source path"
    if rec["status"] == "done":
        outs = rec.get("outputs")
        if not isinstance(outs, list) or not all(isinstance(o, dict)
                                                and isinstance(o.get("path"), str) for o in outs):
            return "outputs are not a list of files"
        for o in outs:
            if not _inside(os.path.abspath(o["path"]), out_dir):
                return f"output {o['path']} is outside {out_dir}"
    return ""


def load_manifest(out_dir):
    """The last manifest record of every input, as a dict keyed by relative input path."""
    return read_manifest(out_dir).entries


def _outputs_intact(entry):
    """Every output of a done record still exists with its recorded size and hash."""
    outs = entry.get("outputs")
    if not isinstance(outs, list) or not outs:
        return False
    for o in outs:
        try:
            if os.path.getsize(o["path"]) != o["size"] or _file_digest(o["path"]) != o["sha256"]:
                return False
        except (OSError, KeyError, TypeError):
            return False
    return True


def _open_own_file(path, mode):
    """Open a file the batch owns in OUT (the lock, the manifest) without following a
    symbolic link planted there (it would send the writes to another file).

    mode : "a+" (lock: read and write, created) or "a" (manifest: append, created).
    """
    flags = os.O_CREAT | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    flags |= os.O_RDWR if mode == "a+" else os.O_WRONLY
    if os.path.islink(path):
        raise ParameterError(f"{path} is a symbolic link; the batch writes only its own files "
                             "there: remove the link")
    try:
        fd = os.open(path, flags, 0o644)
    except IsADirectoryError:
        raise ParameterError(f"{path} is a folder; move it away") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ParameterError(f"{path} is a symbolic link; the batch writes only its own "
                                 "files there: remove the link") from None
        raise ParameterError(f"cannot open {path} ({exc.strerror})") from None
    return os.fdopen(fd, mode, encoding="utf-8")


class BatchLock:
    """Exclusive lock on an output folder for the length of a batch (``flock``)."""

    def __init__(self, out_dir):
        self.path = os.path.join(out_dir, LOCK)
        self.fh = None

    def __enter__(self):
        self.fh = _open_own_file(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "unknown"
            self.fh.close()
            raise ParameterError(f"another batch is writing into {os.path.dirname(self.path)} "
                                 f"(pid {holder}); wait for it or choose another output "
                                 "folder") from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(str(os.getpid()))
        self.fh.flush()
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()
        return False


def _compact(out_dir, manifest):
    """Rewrite the manifest with one line per input (atomically)."""
    text = "".join(json.dumps(rec, sort_keys=True) + "\n"
                   for _, rec in sorted(manifest.entries.items()))
    fileio.write_text(os.path.join(out_dir, MANIFEST), text)
