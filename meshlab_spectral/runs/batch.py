"""Batch segmentation of many meshes: resumable, crash-tolerant, local or on Dask.

Rules (docs/cli.md, "Batch", states them for users)
----------------------------------------------------------
- Paths are resolved once, up front, to absolute paths: the working
  directory of this process (which a failed pymeshlab load used to change)
  or of a Dask worker never decides where an output goes.
- Outputs: ``OUT/{relative path without extension}.ply`` and/or ``.seg``.
  When several inputs would share an output name (``a.ply``, ``a.off`` and
  ``a.OBJ``; compared case-insensitively), each of them gets its extension
  in the name instead: ``a_ply.ply``, ``a_off.ply``, ``a_OBJ.ply``.
- An output is never written onto an input: such a plan (``batch DIR DIR``
  with PLY output) is refused before anything runs. Files under OUT, and
  files the manifest lists as outputs, are never taken as inputs, so OUT
  may live inside the input folder.
- One batch at a time per OUT: ``OUT/.meshlab-spectral.lock`` is held
  (``flock``) for the whole run; a second batch into the same OUT stops with
  an error naming the first one's pid. Temporary files are named after
  their writer's pid and only those of writers that no longer run are
  removed, never another process's write in progress.

Manifest
--------
``OUT/manifest.jsonl`` is append-only: one JSON line per finished mesh with
the input (path relative to the input root), the task key (SHA-256 of the
input's bytes, the parameters and the package version), the status
(``done`` or ``failed``), the error, the time, and for ``done`` the outputs
with their size and SHA-256. The last line of an input wins; the file is
compacted to one line per input at the end of a run. A rerun skips an
input whose last record is ``done`` with the same key and whose outputs
still have their recorded size and hash; everything else (new, changed,
interrupted, outputs edited or deleted) is redone; ``failed`` inputs with an
unchanged key are skipped unless ``retry_failed``. Unreadable lines (a
batch killed mid-write) are skipped and reported, and so are records the
batch cannot have written (no absolute source path, or an output outside
OUT: a hand edit pointing an output at another input would otherwise make
that input look produced); compaction drops both. A manifest that cannot
be read at all is an error, never silently dropped.

Failures (unreadable file, no faces, crash inside pymeshlab, time limit,
memory limit) are recorded and reported; they never stop the other meshes.
``failures.txt`` lists every input whose last record is a failure.
"""

from __future__ import annotations

import errno
import fcntl
import glob
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field

from ..errors import MeshError, ParameterError
from ..meshlab import fileio
from ..meshlab.meshfile import MESH_FORMATS, up_axis_for

__all__ = ["MESH_EXTENSIONS", "find_inputs", "plan_outputs", "task_key", "segment_file",
           "run_batch", "BatchSummary", "load_manifest", "BatchLock"]

MESH_EXTENSIONS = MESH_FORMATS
MANIFEST = "manifest.jsonl"
LOCK = ".meshlab-spectral.lock"


def _inside(path, folder):
    return os.path.commonpath([path, folder]) == folder


def find_inputs(source, exclude_dir=None):
    """Mesh files of a folder (recursively) or a glob pattern, sorted.

    Parameters
    ----------
    source : str, folder or glob pattern.
    exclude_dir : str, optional; files under this folder are left out (the
        batch's own output folder when it lies inside the input folder).

    Returns
    -------
    (root, list of absolute paths); ``root`` is the folder relative names refer to.

    Raises
    ------
    ParameterError when the folder does not exist or nothing matches.
    """
    if os.path.isdir(source):
        root = os.path.abspath(source)
        paths = [os.path.join(d, f) for d, _, files in os.walk(root) for f in files
                 if f.lower().endswith(MESH_EXTENSIONS)]
    else:
        if not glob.has_magic(source):
            raise ParameterError(f"{source}: no such folder (give a folder or a glob pattern)")
        paths = [os.path.abspath(p) for p in glob.glob(source, recursive=True)
                 if os.path.isfile(p) and p.lower().endswith(MESH_EXTENSIONS)]
        if not paths:
            raise ParameterError(f"{source}: no mesh files ({', '.join(MESH_EXTENSIONS)}) match")
        root = os.path.commonpath([os.path.dirname(p) for p in paths])
    if exclude_dir is not None and exclude_dir != root:
        paths = [p for p in paths if not _inside(p, exclude_dir)]
    return root, sorted(paths)


def plan_outputs(rels, out_dir, fmt):
    """Output paths of every input, with the collision rule of the module doc.

    Parameters
    ----------
    rels : list of str, input paths relative to the input root.
    out_dir : str, absolute output folder.
    fmt : {"ply", "seg", "both"}

    Returns
    -------
    dict rel -> list of absolute output paths.
    """
    stems: dict = {}
    for rel in rels:
        stems.setdefault(os.path.splitext(rel)[0].lower(), []).append(rel)
    plan = {}
    for rel in rels:
        stem, ext = os.path.splitext(rel)
        if len(stems[stem.lower()]) > 1:
            stem = f"{stem}_{ext[1:]}"
        outs = []
        if fmt in ("ply", "both"):
            outs.append(os.path.join(out_dir, stem + ".ply"))
        if fmt in ("seg", "both"):
            outs.append(os.path.join(out_dir, stem + ".seg"))
        plan[rel] = outs
    return plan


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


def segment_file(path, outputs, params, threads=1):
    """Segment one file and write its outputs (runs in a worker).

    Parameters
    ----------
    path : str, absolute.
    outputs : list of absolute ``.ply`` and/or ``.seg`` paths.
    params : dict with n_segments, preset, curvature_method, repair, seed, options.

    Returns
    -------
    dict: n_faces, n_segments, seconds, outputs (each path, size and sha256).

    Raises
    ------
    MeshError or ParameterError for a bad mesh or parameters; anything else as
    a plain RuntimeError carrying the message (an exception of pymeshlab's own
    types can abort the Dask client that unpickles it).
    """
    try:
        return _segment_file(path, outputs, params, threads)
    except (MeshError, ParameterError, MemoryError):
        raise
    except Exception as exc:
        raise RuntimeError(f"{type(exc).__name__}: {exc}") from None


def _segment_file(path, outputs, params, threads=1):
    from ..meshlab.filter import apply
    from ..meshlab.io import load_mesh_file, save_meshset

    t = time.perf_counter()
    lm = load_mesh_file(path)
    res = apply(lm.meshset, n_segments=params.get("n_segments"), preset=params["preset"],
                curvature_method=params["curvature_method"], repair=params.get("repair", True),
                seed=params.get("seed", 0), face_groups=lm.face_of_triangle, threads=threads,
                **params.get("options", {}))
    written = []
    for out in outputs:
        if out.endswith(".seg"):
            fileio.write_seg(lm.input_labels(res.segmentation.labels), out)
        else:
            save_meshset(lm.meshset, out, up=up_axis_for(path))
        written.append({"path": out, "size": os.path.getsize(out), "sha256": _file_digest(out)})
    return {"n_faces": int(lm.n_input_faces), "n_segments": int(res.segmentation.n_segments),
            "seconds": time.perf_counter() - t, "outputs": written}


def normalize_params(params):
    """Parameters with every default filled in, so equal settings hash equally."""
    from ..core.presets import DEFAULT_PRESET
    from ..meshlab.curvature import DEFAULT_CURVATURE_METHOD, resolve_curvature_method

    p: dict = {"n_segments": None, "preset": DEFAULT_PRESET,
         "curvature_method": DEFAULT_CURVATURE_METHOD, "repair": True, "seed": 0, "options": {}}
    unknown = set(params) - set(p)
    if unknown:
        raise ParameterError(f"unknown batch parameter(s) {sorted(unknown)}; valid: {sorted(p)}")
    p.update(params)
    p["options"] = dict(p["options"] or {})
    p["curvature_method"] = resolve_curvature_method(p["curvature_method"])
    return p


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


@dataclass
class BatchSummary:
    """Counts of one batch run.

    ``done`` were segmented now, ``skipped`` were already up to date,
    ``failed`` failed now, ``failed_before`` failed in an earlier run with the
    same key and were not retried; ``total`` is their sum.
    """

    done: int
    skipped: int
    failed: int
    failed_before: int
    total: int
    seconds: float
    failures: list
    problems: list

    @property
    def ok(self):
        return self.failed == 0 and self.failed_before == 0


def _check_limits(timeout, memory_limit_mb):
    if timeout is not None and not (isinstance(timeout, (int, float)) and math.isfinite(timeout)
                                    and timeout > 0):
        raise ParameterError(f"timeout must be a positive number of seconds, got {timeout!r}")
    if memory_limit_mb is not None and not (isinstance(memory_limit_mb, (int, float))
                                            and math.isfinite(memory_limit_mb)
                                            and memory_limit_mb > 0):
        raise ParameterError(f"memory limit must be a positive number of MiB, got "
                             f"{memory_limit_mb!r}")


def run_batch(source, out_dir, params, *, jobs=None, fmt="ply", timeout=600.0,
              memory_limit_mb=None, dask_client=None, retry_failed=False, progress=None,
              threads=1):
    """Segment every mesh of ``source`` into ``out_dir`` (rules: module doc).

    Parameters
    ----------
    source : str, folder or glob pattern.
    out_dir : str
    params : dict, see :func:`segment_file`.
    jobs : int, local worker processes (default: all cores).
    fmt : {"ply", "seg", "both"}
    timeout : float, seconds per mesh (local pool), > 0, or None for no limit.
    memory_limit_mb : float, address-space limit per local worker, > 0, or None.
    dask_client : dask.distributed.Client, optional; sends the tasks to its cluster.
    retry_failed : bool, redo inputs that failed before with the same key.
    progress : callable(done, total), optional.
    threads : int, BLAS threads inside each mesh's segmentation (not part of the task key:
        the same settings give the same labels).

    Returns
    -------
    BatchSummary
    """
    if fmt not in ("ply", "seg", "both"):
        raise ParameterError(f"format must be ply, seg or both, got {fmt!r}")
    _check_limits(timeout, memory_limit_mb)
    t0 = time.perf_counter()
    params = normalize_params(params)
    out_dir = os.path.abspath(out_dir)
    root, paths = find_inputs(source, exclude_dir=out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ParameterError(f"{out_dir} exists and is not a folder")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create the output folder {out_dir} ({exc.strerror})") \
            from None
    with BatchLock(out_dir):
        manifest = read_manifest(out_dir)
        produced = {os.path.abspath(o["path"]) for e in manifest.entries.values()
                    for o in (e.get("outputs") or []) if isinstance(o, dict) and "path" in o}
        paths = [p for p in paths if p not in produced]
        rels = [os.path.relpath(p, root) for p in paths]
        plan = plan_outputs(rels, out_dir, fmt)
        clash = sorted(o for outs in plan.values() for o in outs if o in set(paths))
        if clash:
            raise ParameterError(f"outputs would replace inputs ({', '.join(clash[:3])}); "
                                 "choose an output folder other than the input folder")
        todo, skipped, failed_before, fresh = [], 0, 0, []
        for path, rel in zip(paths, rels):
            try:
                key = task_key(path, params)
            except OSError as exc:
                fresh.append({"input": rel, "source": path, "status": "failed", "key": None,
                              "error": f"cannot read: {exc.strerror or exc}"})
                continue
            entry = manifest.entries.get(rel, {})
            if entry.get("key") == key:
                if entry.get("status") == "done" and _outputs_intact(entry) \
                        and [o["path"] for o in entry["outputs"]] == plan[rel]:
                    skipped += 1
                    continue
                if entry.get("status") == "failed" and not retry_failed:
                    failed_before += 1
                    continue
            todo.append((rel, path, plan[rel], key))
        log = _open_own_file(os.path.join(out_dir, MANIFEST), "a")
        finished = [0]

        def record(rec):
            manifest.entries[rec["input"]] = rec
            log.write(json.dumps(rec, sort_keys=True) + "\n")
            log.flush()

        for rec in fresh:
            record(rec)
        keys = {rel: (path, key) for rel, path, _, key in todo}

        def on_done(rel, ok, value, error, seconds):
            path, key = keys[rel]
            rec = {"input": rel, "source": path, "key": key, "status": "done" if ok else "failed",
                   "seconds": seconds, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
            if ok:
                rec.update(value)
            else:
                rec["error"] = error
            record(rec)
            finished[0] += 1
            if progress is not None:
                progress(finished[0], len(todo))

        try:
            if dask_client is not None:
                _run_dask(dask_client, todo, params, on_done, threads)
            elif todo:
                from ..isolation.pool import run_tasks

                tasks = [(rel, (path, outs, params), {"threads": threads})
                         for rel, path, outs, _ in todo]
                run_tasks(segment_file, tasks, jobs, timeout=timeout,
                          memory_limit_mb=memory_limit_mb,
                          on_result=lambda r: on_done(r.key, r.ok, r.value, r.error, r.seconds))
        finally:
            log.close()
            _compact(out_dir, manifest)
        failures = [{"input": rel, "error": e.get("error")}
                    for rel, e in sorted(manifest.entries.items()) if e.get("status") == "failed"
                    and rel in set(rels)]
        report = "".join(f"{f['input']}\t{(f['error'] or '').splitlines()[0] if f['error'] else ''}\n"
                         for f in failures)
        fileio.write_text(os.path.join(out_dir, "failures.txt"), report)
    n_failed_now = len(fresh) + sum(1 for rel, *_ in todo
                                    if manifest.entries[rel]["status"] == "failed")
    return BatchSummary(done=len(todo) + len(fresh) - n_failed_now, skipped=skipped,
                        failed=n_failed_now, failed_before=failed_before,
                        total=len(paths), seconds=time.perf_counter() - t0,
                        failures=failures, problems=manifest.problems)


def _compact(out_dir, manifest):
    """Rewrite the manifest with one line per input (atomically)."""
    text = "".join(json.dumps(rec, sort_keys=True) + "\n"
                   for _, rec in sorted(manifest.entries.items()))
    fileio.write_text(os.path.join(out_dir, MANIFEST), text)


def _run_dask(client, todo, params, on_done, threads=1):
    """Submit every mesh to a Dask cluster; lost workers' tasks are rerun by Dask."""
    from distributed import as_completed

    futures: dict = {}
    for rel, path, outs, key in todo:
        # key= makes resubmission idempotent; pure=False would duplicate work.
        fut = client.submit(segment_file, path, outs, params, threads,
                            key=f"mls-{key[:32]}-{len(futures)}", retries=1)
        futures[fut] = rel
    for fut in as_completed(list(futures)):
        rel = futures[fut]
        try:
            value = fut.result()
            on_done(rel, True, value, None, value.get("seconds", 0.0))
        except Exception as exc:  # a mesh's error, or KilledWorker after repeated crashes
            on_done(rel, False, None, f"{type(exc).__name__}: {exc}", 0.0)
