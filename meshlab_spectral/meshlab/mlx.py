"""MLX filter scripts that mix native MeshLab filters with this package's filters.

pymeshlab's own ``load_filter_script`` only knows compiled filters, prints
but does not raise on a missing or malformed file, segfaults on an empty
MeshSet, and fails with "Something really bad happened" on an unknown
filter only when it reaches it. :func:`load_script` instead validates the
whole script first: XML syntax, every filter name, every parameter name,
every value's type (and that input files exist), reporting the line and the
valid names. Only then does :func:`run_script` execute it: native filters
one at a time through pymeshlab's own script machinery (MeshLab's XML
parameter syntax, untouched), package filters through
:func:`meshlab_spectral.meshlab.filter.apply`.

Package filters (``<filter name="...">`` with ``<Param>`` entries in
MeshLab's syntax, ``type`` optional):

``Spectral Shape Index Segmentation``
    ``Segments`` (RichInt, 0 = automatic), ``Preset`` (RichString),
    ``CurvatureMethod`` (RichString), ``Attribute`` (RichString, base name),
    ``SplitLayers``, ``Color``, ``Quality``, ``Repair`` (RichBool), ``Seed``
    (RichInt), and any preset option by its name (e.g. ``concavity``).
``Save Segmentation Labels``
    ``FileName`` (RichSaveFile): the last segmentation's labels as ``.seg``.
``Save Current Mesh``
    ``FileName`` (RichSaveFile): the current mesh, atomically.
``Save Segment Layers``
    ``Pattern`` (RichString, default ``{stem}_part{i}.ply``): every layer made
    by the last ``SplitLayers`` run, ``{i}`` the segment id and ``{stem}``
    the current mesh's label.

Relative file names are resolved against ``base_dir`` (the CLI uses the
output file's folder).
"""

from __future__ import annotations

import difflib
import os
import re
import tempfile
import xml.parsers.expat
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

from ..errors import ParameterError, ScriptError
from ..core.presets import OPTION_DOCS

__all__ = ["Step", "FilterScript", "load_script", "parse_script", "run_script", "compose",
           "segment_filter_xml", "SEGMENT_FILTER", "PACKAGE_FILTERS"]

SEGMENT_FILTER = "Spectral Shape Index Segmentation"

#: Package filters: parameter name -> (type, default).
PACKAGE_FILTERS = {
    SEGMENT_FILTER: {
        "Segments": ("RichInt", 0),
        "Preset": ("RichString", None),
        "CurvatureMethod": ("RichString", None),
        "Attribute": ("RichString", "segment"),
        "SplitLayers": ("RichBool", False),
        "Color": ("RichBool", True),
        "Quality": ("RichBool", True),
        "Repair": ("RichBool", False),
        "Seed": ("RichInt", 0),
        **{name: (None, None) for name in OPTION_DOCS},
    },
    "Save Segmentation Labels": {"FileName": ("RichSaveFile", None)},
    "Save Current Mesh": {"FileName": ("RichSaveFile", None)},
    "Save Segment Layers": {"Pattern": ("RichString", "{stem}_part{i}.ply")},
}

_REQUIRED = {"Save Segmentation Labels": ("FileName",), "Save Current Mesh": ("FileName",)}


@dataclass
class Step:
    """One filter of a script.

    Attributes
    ----------
    name : str, the filter name as written.
    line : int, 1-based line of its ``<filter>`` tag.
    params : dict, name -> dict of the ``<Param>`` attributes (plus ``line``).
    native : str or None, the pymeshlab function name for a native filter.
    xml : str, the element re-serialised (native filters).
    """

    name: str
    line: int
    params: dict = field(default_factory=dict)
    native: str | None = None
    xml: str = ""


@dataclass
class FilterScript:
    """A parsed and validated script."""

    path: str
    steps: list


def _python_name(gui_name):
    """MeshLab GUI filter name -> pymeshlab's (old-style) function name."""
    return re.sub(r"[^0-9a-z]+", "_", gui_name.lower()).strip("_")


_NATIVE = {}


def _native_tables():
    """(old->new name map, set of pymeshlab filter names, introspection MeshSet)."""
    if not _NATIVE:
        import pymeshlab

        keys_path = os.path.join(os.path.dirname(pymeshlab.__file__), "keys.txt")
        mapping = {}
        if os.path.exists(keys_path):
            with open(keys_path) as fh:
                for line in fh:
                    parts = line.split()
                    if len(parts) == 2:
                        mapping[parts[0]] = parts[1]
        probe = pymeshlab.MeshSet()
        probe.create_tetrahedron()
        _NATIVE.update(mapping=mapping, names=set(pymeshlab.filter_list()), probe=probe,
                       params={})
    return _NATIVE


def _native_params(name):
    t = _native_tables()
    if name not in t["params"]:
        try:
            t["params"][name] = set(t["probe"].filter_parameter_values(name))
        except Exception:  # some filters need several meshes or rasters to list parameters
            t["params"][name] = None
    return t["params"][name]


def _resolve_native(gui_name):
    t = _native_tables()
    old = _python_name(gui_name)
    new = t["mapping"].get(old, old)
    return new if new in t["names"] else None


_BOOL = {"true": True, "false": False, "1": True, "0": False}


def _check_value(step, pname, attrs, ptype, base_dir, errors):
    value = attrs.get("value")
    line = attrs["line"]
    where = f"line {line}: filter {step.name!r} parameter {pname!r}"
    if value is None:
        errors.append(f"{where}: missing value attribute")
        return
    ptype = attrs.get("type") or ptype
    try:
        if ptype == "RichInt":
            int(value)
        elif ptype in ("RichFloat", "RichAbsPerc", "RichDynamicFloat", "RichPercentage"):
            float(value)
        elif ptype == "RichBool":
            if value.lower() not in _BOOL:
                raise ValueError("expected true or false")
        elif ptype == "RichEnum":
            idx = int(value)
            card = attrs.get("enum_cardinality")
            if card is not None and not 0 <= idx < int(card):
                raise ValueError(f"enum index must be in 0..{int(card) - 1}")
        elif ptype in ("RichPosition", "RichDirection", "RichPoint3f"):
            if len([float(x) for x in value.replace(",", " ").split()]) != 3:
                raise ValueError("expected three numbers")
        elif ptype == "RichFileOpen":
            path = value if os.path.isabs(value) else os.path.join(base_dir, value)
            if not os.path.exists(path):
                raise ValueError(f"file {path} does not exist")
        elif ptype == "RichSaveFile":
            if not value:
                raise ValueError("empty file name")
    except ValueError as exc:
        errors.append(f"{where}: value {value!r} is not a valid {ptype} ({exc})")


def parse_script(text, path="<script>"):
    """Parse MLX text into steps (no validation of names).

    Raises
    ------
    ScriptError on malformed XML or a document that is not a FilterScript.
    """
    steps = []
    stack = []
    root = {}
    parser = xml.parsers.expat.ParserCreate()

    def start(tag, attrs):
        line = parser.CurrentLineNumber
        if not root:
            root["tag"] = tag
            if tag != "FilterScript":
                raise ScriptError(f"{path} line {line}: root element is <{tag}>, expected <FilterScript>")
        elif tag in ("filter", "xmlfilter"):
            if "name" not in attrs:
                raise ScriptError(f"{path} line {line}: <{tag}> without a name attribute")
            steps.append(Step(attrs["name"], line))
            stack.append(tag)
        elif tag in ("Param", "xmlparam"):
            if not steps or not stack:
                raise ScriptError(f"{path} line {line}: <{tag}> outside a <filter>")
            if "name" not in attrs:
                raise ScriptError(f"{path} line {line}: <{tag}> without a name attribute")
            steps[-1].params[attrs["name"]] = {**attrs, "line": line}

    def end(tag):
        if tag in ("filter", "xmlfilter") and stack:
            stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(text, True)
    except xml.parsers.expat.ExpatError as exc:
        raise ScriptError(f"{path} line {exc.lineno}: malformed XML ({xml.parsers.expat.ErrorString(exc.code)})") from None
    if not root:
        raise ScriptError(f"{path}: empty script (no <FilterScript> element)")
    return steps


def _serialize(step):
    parts = [f" <filter name={quoteattr(step.name)}>"]
    for attrs in step.params.values():
        a = " ".join(f"{k}={quoteattr(str(v))}" for k, v in attrs.items() if k != "line")
        parts.append(f"  <Param {a}/>")
    parts.append(" </filter>")
    return "\n".join(parts)


def load_script(path, base_dir=None):
    """Read and validate an MLX script; nothing is executed.

    Parameters
    ----------
    path : str, the ``.mlx`` file.
    base_dir : str, folder for relative file names (default: the script's folder).

    Returns
    -------
    FilterScript

    Raises
    ------
    ScriptError listing every problem with its line, and the valid names.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ScriptError(f"{path}: no such script file")
    with open(path, encoding="utf-8", errors="replace") as fh:
        text = fh.read()
    base_dir = base_dir or os.path.dirname(os.path.abspath(path))
    steps = parse_script(text, path)
    errors = []
    for step in steps:
        if step.name in PACKAGE_FILTERS:
            spec = PACKAGE_FILTERS[step.name]
            for pname, attrs in step.params.items():
                if pname not in spec:
                    close = difflib.get_close_matches(pname, spec, n=3)
                    errors.append(f"line {attrs['line']}: filter {step.name!r} has no parameter "
                                  f"{pname!r}" + (f" (did you mean {', '.join(close)}?)" if close else "")
                                  + f"; valid: {', '.join(spec)}")
                    continue
                _check_value(step, pname, attrs, spec[pname][0] or attrs.get("type", "RichString"),
                             base_dir, errors)
            for req in _REQUIRED.get(step.name, ()):
                if req not in step.params:
                    errors.append(f"line {step.line}: filter {step.name!r} needs parameter {req!r}")
            continue
        native = _resolve_native(step.name)
        if native is None:
            known = list(PACKAGE_FILTERS)
            close = difflib.get_close_matches(_python_name(step.name),
                                              list(_native_tables()["mapping"]), n=3)
            errors.append(f"line {step.line}: unknown filter {step.name!r}"
                          + (f" (close native filters: {', '.join(close)})" if close else "")
                          + f"; package filters: {', '.join(known)}; native filters are MeshLab's "
                            "GUI names as saved by MeshLab or pymeshlab's save_filter_script")
            continue
        step.native = native
        valid = _native_params(native)
        for pname, attrs in step.params.items():
            if valid is not None and pname.lower() not in valid:
                close = difflib.get_close_matches(pname.lower(), sorted(valid), n=3)
                errors.append(f"line {attrs['line']}: filter {step.name!r} has no parameter "
                              f"{pname!r}" + (f" (did you mean {', '.join(close)}?)" if close else "")
                              + f"; valid: {', '.join(sorted(valid)) or 'none'}")
                continue
            _check_value(step, pname, attrs, attrs.get("type", "RichString"), base_dir, errors)
        step.xml = _serialize(step)
    if errors:
        raise ScriptError(f"{path}: {len(errors)} problem(s), nothing was run:\n  " + "\n  ".join(errors))
    return FilterScript(path, steps)


def _value(attrs, ptype):
    v = attrs["value"]
    ptype = attrs.get("type") or ptype
    if ptype == "RichInt":
        return int(v)
    if ptype == "RichBool":
        return _BOOL[v.lower()]
    if ptype in ("RichFloat", "RichAbsPerc", "RichDynamicFloat", "RichPercentage"):
        return float(v)
    if ptype is None:
        # Preset options without a declared type: JSON-ish literals.
        import json

        try:
            out = json.loads(v)
        except json.JSONDecodeError:
            return v
        return tuple(out) if isinstance(out, list) else out
    return v


class _quiet_stdout:
    """Silence C-level stdout (file descriptor 1) for the duration of a block."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)
        return self

    def __exit__(self, *exc):
        os.dup2(self.saved, 1)
        os.close(self.saved)
        os.close(self.null)
        return False


def _resolve(path, base_dir):
    return path if os.path.isabs(path) else os.path.join(base_dir, path)


def run_script(script, ms, base_dir=None, progress=None):
    """Execute a validated script on ``ms``.

    Parameters
    ----------
    script : FilterScript (from :func:`load_script`) or a path.
    ms : pymeshlab.MeshSet, must hold at least one mesh.
    base_dir : str, folder for relative output names (default: the script's folder).
    progress : callable(done, total), optional.

    Returns
    -------
    list of what each step returned (ApplyResult for segmentations, paths for saves).

    Raises
    ------
    ScriptError naming the line of a filter that failed while running.
    """
    from . import fileio
    from .filter import apply, save_meshset

    if not isinstance(script, FilterScript):
        script = load_script(script, base_dir)
    base_dir = base_dir or os.path.dirname(os.path.abspath(script.path))
    if ms.mesh_number() == 0:
        raise ScriptError(f"{script.path}: the MeshSet is empty; load a mesh before running a "
                          "script (pymeshlab's apply_filter_script would crash)")
    outputs = []
    last = None
    for i, step in enumerate(script.steps):
        where = f"{script.path} line {step.line}: filter {step.name!r}"
        try:
            if step.native:
                fd, tmp = tempfile.mkstemp(suffix=".mlx")
                os.close(fd)
                try:
                    with open(tmp, "w") as fh:
                        fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n" + step.xml + "\n</FilterScript>\n")
                    with _quiet_stdout():  # pymeshlab prints each filter it reads
                        ms.clear_filter_script()
                        ms.load_filter_script(tmp)
                        ms.apply_filter_script()
                finally:
                    os.remove(tmp)
                outputs.append(None)
            elif step.name == SEGMENT_FILTER:
                spec = PACKAGE_FILTERS[SEGMENT_FILTER]
                p = {k: _value(a, spec[k][0]) for k, a in step.params.items()}
                kw = {}
                for k in list(p):
                    if k in OPTION_DOCS:
                        kw[k] = p.pop(k)
                k = p.get("Segments", 0)
                extra = {}
                if p.get("Preset"):
                    extra["preset"] = p["Preset"]
                if p.get("CurvatureMethod"):
                    extra["curvature_method"] = p["CurvatureMethod"]
                last = apply(ms, n_segments=k or None, attribute=p.get("Attribute", "segment"),
                             split_layers=p.get("SplitLayers", False), color=p.get("Color", True),
                             quality=p.get("Quality", True), repair=p.get("Repair", False),
                             seed=p.get("Seed", 0), **extra, **kw)
                outputs.append(last)
            elif step.name == "Save Segmentation Labels":
                if last is None:
                    raise ScriptError("no segmentation before it in the script")
                out = _resolve(step.params["FileName"]["value"], base_dir)
                fileio.write_seg(last.segmentation.labels, out)
                outputs.append(out)
            elif step.name == "Save Current Mesh":
                out = _resolve(step.params["FileName"]["value"], base_dir)
                save_meshset(ms, out)
                outputs.append(out)
            elif step.name == "Save Segment Layers":
                if last is None or not last.layer_ids:
                    raise ScriptError("needs a segmentation with SplitLayers=true before it")
                pattern = step.params.get("Pattern", {}).get("value", "{stem}_part{i}.ply")
                current = ms.current_mesh_id()
                stem = os.path.splitext(ms.current_mesh().label() or "mesh")[0]
                saved = []
                for seg_id, layer in enumerate(last.layer_ids):
                    ms.set_current_mesh(layer)
                    out = _resolve(pattern.format(i=seg_id, stem=stem), base_dir)
                    save_meshset(ms, out)
                    saved.append(out)
                ms.set_current_mesh(current)
                outputs.append(saved)
        except ScriptError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except (ParameterError, ValueError) as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except Exception as exc:  # pymeshlab's exceptions do not share a base class
            msg = str(exc).strip().replace("\n", " ")
            raise ScriptError(f"{where} failed: {msg}") from None
        if progress is not None:
            progress(i + 1, len(script.steps))
    return outputs


def segment_filter_xml(n_segments=None, preset=None, **params):
    """The ``<filter>`` element of a segmentation step, for recording chains.

    Parameters
    ----------
    n_segments : int or None (automatic).
    preset : str, optional.
    **params : other package-filter parameters by their MLX names
        (``SplitLayers=True``) or preset options (``concavity=3.0``).
    """
    spec = PACKAGE_FILTERS[SEGMENT_FILTER]
    items = [("Segments", "RichInt", str(n_segments or 0))]
    if preset:
        items.append(("Preset", "RichString", preset))
    for k, v in params.items():
        if k not in spec:
            raise ParameterError(f"unknown parameter {k!r}; valid: {', '.join(spec)}")
        t = spec[k][0]
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif v is None:
            v = "null"
        elif isinstance(v, (tuple, list)):
            import json

            v = json.dumps(list(v))
        items.append((k, t, str(v)))
    body = "\n".join(f"  <Param name={quoteattr(n)}" + (f" type={quoteattr(t)}" if t else "")
                     + f" value={quoteattr(v)}/>" for n, t, v in items)
    return f" <filter name={quoteattr(SEGMENT_FILTER)}>\n{body}\n </filter>"


def compose(path, *parts):
    """Write one MLX script from parts, atomically.

    Parameters
    ----------
    path : str, output ``.mlx``.
    *parts : each a path of an existing script (saved by MeshLab, by pymeshlab's
        ``save_filter_script`` or by this function) whose filters are copied,
        or a ``<filter>`` element string (see :func:`segment_filter_xml`).
    """
    from . import fileio

    chunks = []
    for part in parts:
        if isinstance(part, str) and part.lstrip().startswith("<filter"):
            chunks.append(part)
            continue
        with open(part, encoding="utf-8") as fh:
            text = fh.read()
        steps = parse_script(text, part)
        chunks.extend(_serialize(s) for s in steps)
    fileio.write_text(path, "<!DOCTYPE FilterScript>\n<FilterScript>\n" + "\n".join(chunks)
                      + "\n</FilterScript>\n")
