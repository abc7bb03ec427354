"""Benchmark runner on the Princeton Segmentation Benchmark layout.

Layout (a folder, or a ``.tar``/``.tar.xz`` that unpacks to one)::

    off/{id}.off                       meshes
    seg/Benchmark/{id}/{id}_{j}.seg    human segmentations
    nseg_*.tsv                         id, category, k (beside the folder or the archive)

Every model in the table is segmented at its target ``k`` (or with the
automatic stopping rule), compared with every human segmentation, and the
scores are averaged per model, then per category, then over all models, as
the benchmark does. The same run measures three reference rows: ``Human``
(each human segmentation against the other humans of its model,
leave-one-out), ``None`` (one segment) and ``Every`` (one segment per face).
"""

from __future__ import annotations

import csv
import glob
import json
import os
import re
import sys
import tarfile
import time

import numpy as np

from ..errors import ParameterError
from ..meshlab import fileio
from ..isolation.pool import peak_rss_mb, reset_peak_rss, run_tasks
from .metrics import METRICS, MeshEvaluator, npri_from_terms, same_segment_fraction

__all__ = ["resolve_data", "read_table", "benchmark_model", "run_benchmark", "summarize",
           "write_report", "REFERENCE_ROWS"]

REFERENCE_ROWS = ("Human", "None", "Every")


def _find_table(folder):
    found = sorted(glob.glob(os.path.join(folder, "nseg_*.tsv")))
    return found[0] if found else None


_DATA_HINT = ("the Princeton Segmentation Benchmark (https://segeval.cs.princeton.edu/), "
              "a folder with off/ and seg/Benchmark/ or a tar(.xz) of one; in this project's "
              "workspace the development half is ../shared/psb/psb-dev.tar.xz")


def _wanted_member(name, ids):
    """Whether an archive member belongs to one of the model ids (off/ or seg/Benchmark/)."""
    parts = name.replace("\\", "/").split("/")
    for i, part in enumerate(parts):
        if part == "off" and i + 1 < len(parts):
            return os.path.splitext(parts[i + 1])[0] in ids
        if part == "Benchmark" and i + 1 < len(parts):
            return parts[i + 1] in ids
    return False


def resolve_data(path, cache_dir, ids=None):
    """The benchmark folder and its table for a folder or an archive.

    Parameters
    ----------
    path : str, folder holding ``off/`` and ``seg/``, or a tar archive of them.
    cache_dir : str, where an archive is unpacked (reused when already there).
    ids : iterable of str, optional; unpack only these models' files.

    Returns
    -------
    (data_dir, table_path)
    """
    path = os.path.abspath(path)
    if os.path.isdir(path):
        table = _find_table(path) or _find_table(os.path.dirname(path))
        return path, table
    if not os.path.exists(path):
        raise FileNotFoundError(f"--data {path}: no such file or folder; it should be {_DATA_HINT}")
    if not os.path.isfile(path) or not tarfile.is_tarfile(path):
        raise FileNotFoundError(f"--data {path}: neither a folder nor a tar archive; it should be "
                                f"{_DATA_HINT}")
    table = _find_table(os.path.dirname(path))
    target = os.path.join(cache_dir, os.path.basename(path).split(".tar")[0])
    marker = os.path.join(target, ".unpacked")
    if not os.path.exists(marker):
        os.makedirs(target, exist_ok=True)
        try:
            with tarfile.open(path) as tf:
                if ids is None:
                    tf.extractall(target, filter="data")
                    open(marker, "w").close()
                else:
                    wanted = {str(i) for i in ids}
                    members = [m for m in tf.getmembers() if _wanted_member(m.name, wanted)
                               or m.name.endswith(".tsv")]
                    tf.extractall(target, members=members, filter="data")
        except tarfile.FilterError as exc:
            # The "data" filter refuses members that are absolute, leave the folder, or are
            # links out of it or devices: an archive made to write elsewhere.
            raise ParameterError(f"--data {path}: refusing the archive: member "
                                 f"{exc.tarinfo.name!r} {_filter_reason(exc)}") from None
        except (tarfile.TarError, EOFError) as exc:
            raise ParameterError(f"--data {path}: cannot unpack the archive ({exc})") from None
    inner = target
    if not os.path.isdir(os.path.join(inner, "off")):
        subs = [d for d in glob.glob(os.path.join(target, "*")) if os.path.isdir(os.path.join(d, "off"))]
        if subs:
            inner = subs[0]
    return inner, table or _find_table(inner)


def _filter_reason(exc):
    """What tarfile's data filter objected to, in words."""
    reasons = {"AbsolutePathError": "has an absolute path",
               "OutsideDestinationError": "would be written outside the unpack folder",
               "SpecialFileError": "is a device or other special file",
               "AbsoluteLinkError": "is a link to an absolute path",
               "LinkOutsideDestinationError": "is a link out of the unpack folder"}
    return reasons.get(type(exc).__name__, f"is refused by tarfile's data filter ({exc})")


_ID = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")


def read_table(table_path):
    """Rows ``(id, category, k)`` of an ``nseg_*.tsv`` table."""
    if table_path is None or not os.path.exists(table_path):
        raise FileNotFoundError("no nseg_*.tsv table found beside the data; pass --table")
    with open(table_path) as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    out = []
    for n, r in enumerate(rows, 2):
        mid = r.get("id") or ""
        # Ids become file names ({id}.seg under --out): plain names only.
        if not _ID.match(mid) or ".." in mid:
            raise ValueError(f"{table_path} line {n}: model id {mid!r} is not a plain name "
                             "(letters, digits, _ . -)")
        try:
            out.append((mid, r["category"], int(r["k"])))
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{table_path} line {n}: needs id, category and an integer k") from None
    return out


def _read_labels(path):
    with open(path) as fh:
        return np.array(fh.read().split(), dtype=np.int64)


def read_references(data_dir, model_id, n_faces):
    """Human segmentations of one model, each an (n_faces,) int array, sorted by j."""
    paths = glob.glob(os.path.join(data_dir, "seg", "Benchmark", str(model_id), f"{model_id}_*.seg"))
    paths.sort(key=lambda p: int(os.path.basename(p).rsplit("_", 1)[1].split(".")[0]))
    refs = []
    for p in paths:
        lab = _read_labels(p)
        if lab.size != n_faces:
            raise ValueError(f"{p}: {lab.size} labels for {n_faces} faces")
        refs.append(lab)
    if not refs:
        raise FileNotFoundError(f"no human segmentations for model {model_id}")
    return refs


def benchmark_model(model_id, category, k, data_dir, out_dir, preset, options, auto,
                    references=True, seed=0):
    """Segment one model and score it (runs in a worker process).

    Returns
    -------
    dict with id, category, k, n_segments, n_faces, seconds, peak_mb, the
    method's scores and, if ``references``, the reference rows' scores.
    Scores carry ``PRI`` and ``Pbar`` instead of NPRI (it needs the whole
    data set; :func:`summarize` completes it).
    """
    from ..meshlab.filter import load_meshset, segment_meshset

    reset_peak_rss()
    path = os.path.join(data_dir, "off", f"{model_id}.off")
    t = time.perf_counter()
    ms = load_meshset(path)
    seg = segment_meshset(ms, None if auto else k, preset, seed=seed, **options)
    seconds = time.perf_counter() - t
    peak = peak_rss_mb()
    m = ms.current_mesh()
    v, f = m.vertex_matrix(), m.face_matrix()
    fileio.write_seg(seg.labels, os.path.join(out_dir, f"{model_id}.seg"))
    refs = read_references(data_dir, model_id, f.shape[0])
    ev = MeshEvaluator(v, f)
    row = {"id": str(model_id), "category": category, "k": int(k),
           "n_segments": seg.n_segments, "n_faces": int(f.shape[0]), "seconds": seconds,
           "peak_mb": peak, "timings": seg.timings,
           "scores": ev.evaluate(seg.labels, refs),
           "ref_fractions": [same_segment_fraction(r) for r in refs]}
    if references:
        n = f.shape[0]
        row["None"] = ev.evaluate(np.zeros(n, np.int64), refs)
        row["Every"] = ev.evaluate(np.arange(n), refs)
        if len(refs) > 1:
            loo = [ev.evaluate(r, refs[:j] + refs[j + 1:]) for j, r in enumerate(refs)]
            row["Human"] = {"loo": loo}
    return row


def _finish(terms, p0):
    out = {k: terms[k] for k in METRICS if k != "NPRI"}
    out["NPRI"] = npri_from_terms(terms["PRI"], terms["Pbar"], p0)
    return out


def _mean_rows(rows):
    out = {}
    for k in METRICS:
        vals = np.array([r[k] for r in rows], float)
        vals = vals[~np.isnan(vals)]
        out[k] = float(vals.mean()) if vals.size else float("nan")
    return out


def summarize(rows, label):
    """Per-model, per-category and overall scores of the method and the reference rows.

    Parameters
    ----------
    rows : list of dicts from :func:`benchmark_model` (successful ones).
    label : str, the method's row name (e.g. the preset).

    Returns
    -------
    dict with ``overall``, ``categories``, ``models`` (the method) and
    ``references`` (the same three objects for Human, None, Every), plus ``p0``.
    """
    fracs = [x for r in rows for x in r["ref_fractions"]]
    p0 = float(np.mean(fracs)) if fracs else 0.5

    def collect(get):
        models = {}
        for r in rows:
            s = get(r)
            if s is not None:
                models[r["id"]] = s
        cats: dict = {}
        for r in rows:
            if r["id"] in models:
                cats.setdefault(r["category"], []).append(models[r["id"]])
        categories = {c: _mean_rows(v) for c, v in cats.items()}
        overall = _mean_rows(list(models.values())) if models else {k: float("nan") for k in METRICS}
        return {"overall": overall, "categories": categories, "models": models}

    method = collect(lambda r: _finish(r["scores"], p0))
    for r in rows:
        method["models"][r["id"]].update(
            category=r["category"], k=r["k"], n_segments=r["n_segments"], n_faces=r["n_faces"],
            seconds=r["seconds"], peak_mb=r["peak_mb"])
    refs = {}
    for name in REFERENCE_ROWS:
        if name == "Human":
            refs[name] = collect(lambda r: _mean_rows([_finish(t, p0) for t in r["Human"]["loo"]])
                                 if "Human" in r else None)
        else:
            refs[name] = collect(lambda r, n=name: _finish(r[n], p0) if n in r else None)
    secs = np.array([r["seconds"] for r in rows]) if rows else np.zeros(1)
    ratio = np.array([r["n_segments"] / r["k"] for r in rows]) if rows else np.zeros(1)
    return {"method": label, "p0": p0, **method, "references": refs,
            "timing": {"median_s": float(np.median(secs)), "max_s": float(secs.max()),
                       "total_s": float(secs.sum()),
                       "median_peak_mb": float(np.median([r["peak_mb"] for r in rows])) if rows else 0.0},
            "segments": {"within_1.5x": float(np.mean((ratio <= 1.5) & (ratio >= 1 / 1.5))),
                         "ratio_quartiles": np.quantile(ratio, [0.25, 0.5, 0.75]).tolist()}}


def _fmt(x):
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.3f}"


def markdown_table(summary):
    """Markdown: overall rows (method + references), then categories x metrics."""
    head = "| row | " + " | ".join(METRICS) + " |\n|---|" + "---|" * len(METRICS) + "\n"
    lines = [f"### Overall ({len(summary['models'])} models)\n", head.rstrip("\n")]
    lines.append(f"| **{summary['method']}** | " + " | ".join(_fmt(summary["overall"][k]) for k in METRICS) + " |")
    for name, ref in summary["references"].items():
        lines.append(f"| {name} | " + " | ".join(_fmt(ref["overall"][k]) for k in METRICS) + " |")
    lines.append(f"\n### Per category: {summary['method']} (Human 1-RI in the last column)\n")
    lines.append("| category | " + " | ".join(METRICS) + " | Human RI_error |")
    lines.append("|---|" + "---|" * (len(METRICS) + 1))
    human = summary["references"].get("Human", {}).get("categories", {})
    for cat, sc in summary["categories"].items():
        lines.append(f"| {cat} | " + " | ".join(_fmt(sc[k]) for k in METRICS)
                     + f" | {_fmt(human.get(cat, {}).get('RI_error'))} |")
    t = summary["timing"]
    lines.append(f"\nTime per mesh (segmentation incl. loading and curvature): median "
                 f"{t['median_s']:.3f} s, max {t['max_s']:.3f} s; median peak memory "
                 f"{t['median_peak_mb']:.0f} MiB.")
    return "\n".join(lines) + "\n"


def bar_chart(summary, path):
    """Bar chart of 1 - RI per category: method, Human, None. Needs matplotlib."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cats = list(summary["categories"])
    series = [(summary["method"], summary["categories"])]
    for name in ("Human", "None"):
        series.append((name, summary["references"][name]["categories"]))
    x = np.arange(len(cats))
    width = 0.8 / len(series)
    fig = Figure(figsize=(max(8, len(cats) * 0.6), 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for i, (name, data) in enumerate(series):
        ax.bar(x + i * width, [data.get(c, {}).get("RI_error", np.nan) for c in cats], width,
               label=name)
    ax.set_xticks(x + width * (len(series) - 1) / 2)
    ax.set_xticklabels(cats, rotation=45, ha="right")
    ax.set_ylabel("1 - Rand Index (lower is better)")
    ax.legend()
    fig.tight_layout()

    def write(tmp):
        fig.savefig(tmp, dpi=110)

    fileio.atomic_write(path, write)


def write_report(summary, failures, out_dir, command):
    """results.json, results.md and (with matplotlib) ri_by_category.png in ``out_dir``."""
    payload = {"command": command, **summary, "failures": failures}
    fileio.write_text(os.path.join(out_dir, "results.json"), json.dumps(payload, indent=1))
    md = f"Command: `{command}`\n\n" + markdown_table(summary)
    if failures:
        md += "\n### Failures\n\n" + "\n".join(f"- {f['id']}: {f['error'].splitlines()[0]}"
                                              for f in failures) + "\n"
    fileio.write_text(os.path.join(out_dir, "results.md"), md)
    try:
        bar_chart(summary, os.path.join(out_dir, "ri_by_category.png"))
    except ImportError:
        print("matplotlib not installed: no bar chart (pip install meshlab-spectral[render])",
              file=sys.stderr)


def run_benchmark(data, out_dir, preset, *, auto=False, jobs=None, options=None, table=None,
                  ids=None, references=True, progress=None, timeout=None, command=""):
    """Segment and score every model of the table; write the report.

    Parameters
    ----------
    data : str, benchmark folder or archive.
    out_dir : str
    preset : str
    auto : bool, automatic stopping instead of the target k.
    jobs : int, worker processes (default all cores).
    options : dict, preset overrides.
    table : str, path of the nseg table (found beside the data by default).
    ids : iterable of str, optional subset of model ids.
    references : bool, also measure Human/None/Every.
    progress : callable(done, total), optional.
    timeout : float, seconds per model.
    command : str, recorded in the report.

    Returns
    -------
    (summary, failures)
    """
    os.makedirs(out_dir, exist_ok=True)
    data_dir, found = resolve_data(data, os.path.join(out_dir, ".data"), ids=ids)
    try:
        rows = read_table(table or found)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if ids is not None:
        wanted = {str(i) for i in ids}
        unknown = sorted(wanted - {r[0] for r in rows})
        if unknown:
            raise ParameterError(f"--ids: {', '.join(unknown[:5])}"
                                 + (f" and {len(unknown) - 5} more" if len(unknown) > 5 else "")
                                 + f" not in the table ({len(rows)} models, ids "
                                 f"{', '.join(r[0] for r in rows[:3])}, ...)")
        rows = [r for r in rows if r[0] in wanted]
    tasks = [(mid, (mid, cat, k, data_dir, out_dir, preset, dict(options or {}), auto),
              {"references": references}) for mid, cat, k in rows]
    done = []

    def on_result(res):
        done.append(res)
        if progress is not None:
            progress(len(done), len(tasks))

    results = run_tasks(benchmark_model, tasks, jobs, timeout=timeout, on_result=on_result)
    order = {r[0]: i for i, r in enumerate(rows)}
    good = sorted([r.value for r in results if r.ok], key=lambda r: order[r["id"]])
    failures = [{"id": r.key, "error": r.error} for r in results if not r.ok]
    summary = summarize(good, preset + (" (auto k)" if auto else ""))
    write_report(summary, failures, out_dir, command)
    return summary, failures
