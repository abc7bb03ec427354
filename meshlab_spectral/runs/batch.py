"""Batch segmentation of many meshes: resumable, crash-tolerant, local or on Dask.

Manifest
--------
``OUTPUT_DIR/manifest.json`` records, per input (path relative to the input
root), the task key (SHA-256 of the input's bytes and of the parameters),
the status (``done`` or ``failed``), the outputs, the error and the time. It
is rewritten atomically after every finished mesh. A rerun skips an input
whose entry is ``done`` with the same key and whose outputs all exist;
everything else (new, changed, interrupted) is redone, and ``failed``
entries with an unchanged key are skipped unless ``retry_failed``. Outputs
are written atomically (temporary file + rename), so a killed batch never
leaves a half-written file under a final name, and redoing a mesh is
idempotent.

Failures (unreadable file, no faces, non-manifold, crash inside pymeshlab,
time limit, memory limit) are recorded and reported; they never stop the
other meshes. ``failures.txt`` lists them after each run.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import time
from dataclasses import dataclass

from ..meshlab import fileio

__all__ = ["MESH_EXTENSIONS", "find_inputs", "task_key", "segment_file", "run_batch",
           "BatchSummary", "load_manifest"]

MESH_EXTENSIONS = (".ply", ".off", ".obj", ".stl")
MANIFEST = "manifest.json"


def find_inputs(source):
    """Mesh files of a folder (recursively) or a glob pattern, sorted.

    Returns
    -------
    (root, list of absolute paths); ``root`` is the folder relative names refer to.
    """
    if os.path.isdir(source):
        root = os.path.abspath(source)
        paths = [os.path.join(d, f) for d, _, files in os.walk(root) for f in files
                 if f.lower().endswith(MESH_EXTENSIONS)]
    else:
        paths = [os.path.abspath(p) for p in glob.glob(source, recursive=True)
                 if os.path.isfile(p) and p.lower().endswith(MESH_EXTENSIONS)]
        root = os.path.commonpath([os.path.dirname(p) for p in paths]) if paths else os.getcwd()
    return root, sorted(paths)


def _file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def task_key(path, params):
    """SHA-256 of the file's content and the JSON of the parameters."""
    from .. import __version__

    blob = json.dumps({"params": params, "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256((_file_digest(path) + blob).encode()).hexdigest()


def _outputs_for(rel, out_dir, fmt):
    stem = os.path.splitext(rel)[0]
    outs = []
    if fmt in ("ply", "both"):
        outs.append(os.path.join(out_dir, stem + ".ply"))
    if fmt in ("seg", "both"):
        outs.append(os.path.join(out_dir, stem + ".seg"))
    return outs


def segment_file(path, outputs, params):
    """Segment one file and write its outputs (runs in a worker).

    Parameters
    ----------
    path : str
    outputs : list of str, ``.ply`` and/or ``.seg`` paths.
    params : dict with n_segments, preset, curvature_method, repair, seed, options.

    Returns
    -------
    dict: n_faces, n_segments, seconds.
    """
    from ..meshlab.filter import apply, load_meshset, save_meshset

    t = time.perf_counter()
    ms = load_meshset(path)
    res = apply(ms, n_segments=params.get("n_segments"), preset=params["preset"],
                curvature_method=params["curvature_method"], repair=params.get("repair", False),
                seed=params.get("seed", 0), **params.get("options", {}))
    for out in outputs:
        if out.endswith(".seg"):
            fileio.write_seg(res.segmentation.labels, out)
        else:
            save_meshset(ms, out)
    return {"n_faces": int(res.segmentation.labels.size),
            "n_segments": int(res.segmentation.n_segments),
            "seconds": time.perf_counter() - t}


def normalize_params(params):
    """Parameters with every default filled in, so equal settings hash equally."""
    from ..meshlab.filter import DEFAULT_CURVATURE_METHOD
    from ..core.presets import DEFAULT_PRESET

    p = {"n_segments": None, "preset": DEFAULT_PRESET,
         "curvature_method": DEFAULT_CURVATURE_METHOD, "repair": False, "seed": 0, "options": {}}
    unknown = set(params) - set(p)
    if unknown:
        raise ValueError(f"unknown batch parameter(s) {sorted(unknown)}; valid: {sorted(p)}")
    p.update(params)
    p["options"] = dict(p["options"] or {})
    return p


def load_manifest(out_dir):
    """The manifest dict (empty if none or unreadable)."""
    path = os.path.join(out_dir, MANIFEST)
    try:
        with open(path) as fh:
            data = json.load(fh)
        return data if isinstance(data, dict) else {}
    except (OSError, json.JSONDecodeError):
        return {}


def _save_manifest(out_dir, manifest):
    text = json.dumps(manifest, indent=1, sort_keys=True)
    fileio.write_text(os.path.join(out_dir, MANIFEST), text)


@dataclass
class BatchSummary:
    """Counts of one batch run."""

    done: int
    skipped: int
    failed: int
    total: int
    seconds: float
    failures: list

    @property
    def ok(self):
        return self.failed == 0


def run_batch(source, out_dir, params, *, jobs=None, fmt="ply", timeout=600.0,
              memory_limit_mb=None, dask_client=None, retry_failed=False, progress=None):
    """Segment every mesh of ``source`` into ``out_dir``.

    Parameters
    ----------
    source : str, folder or glob pattern.
    out_dir : str
    params : dict, see :func:`segment_file`.
    jobs : int, local worker processes (default: all cores).
    fmt : {"ply", "seg", "both"}
    timeout : float, seconds per mesh (local pool).
    memory_limit_mb : float, address-space limit per local worker.
    dask_client : dask.distributed.Client, optional; sends the tasks to its cluster.
    retry_failed : bool, redo inputs that failed before with the same key.
    progress : callable(done, total), optional.

    Returns
    -------
    BatchSummary
    """
    if fmt not in ("ply", "seg", "both"):
        raise ValueError(f"format must be ply, seg or both, got {fmt!r}")
    t0 = time.perf_counter()
    params = normalize_params(params)
    root, paths = find_inputs(source)
    os.makedirs(out_dir, exist_ok=True)
    # Temporary files of a killed earlier run (never mistaken for outputs; tidy up).
    for stale in glob.glob(os.path.join(out_dir, "**", ".tmp-*"), recursive=True):
        try:
            os.remove(stale)
        except OSError:
            pass
    manifest = load_manifest(out_dir)
    todo, skipped = [], 0
    for path in paths:
        rel = os.path.relpath(path, root)
        try:
            key = task_key(path, params)
        except OSError as exc:
            manifest[rel] = {"status": "failed", "error": f"cannot read: {exc}", "key": None}
            continue
        entry = manifest.get(rel, {})
        outs = _outputs_for(rel, out_dir, fmt)
        if entry.get("key") == key:
            if entry.get("status") == "done" and all(os.path.exists(o) for o in outs):
                skipped += 1
                continue
            if entry.get("status") == "failed" and not retry_failed:
                skipped += 1
                continue
        manifest[rel] = {"status": "running", "key": key, "outputs": outs, "input": path}
        todo.append((rel, path, outs, key))
    _save_manifest(out_dir, manifest)
    finished = [0]

    def record(rel, ok, value, error, seconds):
        entry = manifest[rel]
        entry.update(value or {})
        entry.update(status="done" if ok else "failed", seconds=seconds,
                     error=None if ok else error)
        _save_manifest(out_dir, manifest)
        finished[0] += 1
        if progress is not None:
            progress(finished[0], len(todo))

    if dask_client is not None:
        _run_dask(dask_client, todo, params, record)
    elif todo:
        from .pool import run_tasks

        by_key = {rel: rel for rel, *_ in todo}
        tasks = [(rel, (path, outs, params), {}) for rel, path, outs, _ in todo]
        run_tasks(segment_file, tasks, jobs, timeout=timeout, memory_limit_mb=memory_limit_mb,
                  on_result=lambda r: record(by_key[r.key], r.ok, r.value, r.error, r.seconds))
    failures = [{"input": rel, "error": e.get("error")} for rel, e in sorted(manifest.items())
                if e.get("status") == "failed"]
    report = "".join(f"{f['input']}\t{(f['error'] or '').splitlines()[0] if f['error'] else ''}\n"
                     for f in failures)
    fileio.write_text(os.path.join(out_dir, "failures.txt"), report)
    n_failed_now = sum(1 for rel, *_ in todo if manifest[rel]["status"] == "failed")
    return BatchSummary(done=len(todo) - n_failed_now, skipped=skipped, failed=len(failures),
                        total=len(paths), seconds=time.perf_counter() - t0, failures=failures)


def _run_dask(client, todo, params, record):
    """Submit every mesh to a Dask cluster; lost workers' tasks are rerun by Dask."""
    from distributed import as_completed

    futures = {}
    for rel, path, outs, key in todo:
        # key= makes resubmission idempotent; pure=False would duplicate work.
        fut = client.submit(segment_file, path, outs, params, key=f"mls-{key[:32]}-{len(futures)}",
                            retries=1)
        futures[fut] = rel
    for fut in as_completed(list(futures)):
        rel = futures[fut]
        try:
            value = fut.result()
            record(rel, True, value, None, value.get("seconds", 0.0))
        except Exception as exc:  # a mesh's error, or KilledWorker after repeated crashes
            record(rel, False, None, f"{type(exc).__name__}: {exc}", 0.0)
