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

import glob
import json
import math
import os
import time
from dataclasses import dataclass

from ..errors import MeshError, ParameterError
from ..meshlab import fileio
from ..meshlab.meshfile import MESH_FORMATS, up_axis_for


from .manifest import BatchLock, MANIFEST, _compact, _file_digest, _inside, _open_own_file, _outputs_intact, read_manifest, task_key

__all__ = ["find_inputs", "plan_outputs", "segment_file", "normalize_params", "run_batch",
           "BatchSummary", "MESH_EXTENSIONS"]


MESH_EXTENSIONS = MESH_FORMATS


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
    options = dict(params.get("options", {}))
    # The outputs hold the chosen labels only: levels finer than the automatic count
    # (``explore``) would be computed for nothing (a sixth of a batch's time); the
    # labels do not depend on it. An explicit -o explore is kept.
    options.setdefault("explore", 1.0)
    res = apply(lm.meshset, n_segments=params.get("n_segments"), preset=params["preset"],
                curvature_method=params["curvature_method"], repair=params.get("repair", True),
                seed=params.get("seed", 0), face_groups=lm.face_of_triangle, threads=threads,
                **options)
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
    _make_output_folder(out_dir)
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
        todo, skipped, failed_before, fresh = _select_work(paths, rels, plan, manifest, params,
                                                           retry_failed)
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


def _make_output_folder(out_dir):
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ParameterError(f"{out_dir} exists and is not a folder")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"cannot create the output folder {out_dir} ({exc.strerror})") \
            from None


def _select_work(paths, rels, plan, manifest, params, retry_failed):
    """What a run must do: (todo as (rel, path, outputs, key), skipped count, count of
    earlier failures left alone, records of inputs that cannot even be read)."""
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
    return todo, skipped, failed_before, fresh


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
