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
import functools
import keyword
import logging
import os
import re
import tempfile
import xml.parsers.expat
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from ..errors import ParameterError, ScriptError
from ..core.presets import OPTION_DOCS

if TYPE_CHECKING:
    import pymeshlab

    from .._types import PathLike, Progress

__all__ = ["Step", "FilterScript", "load_script", "parse_script", "run_script", "compose",
           "segment_filter_xml", "SEGMENT_FILTER", "PACKAGE_FILTERS"]

SEGMENT_FILTER = "Spectral Shape Index Segmentation"

#: Package filters: parameter name -> (type, default).
PACKAGE_FILTERS: dict[str, dict] = {
    SEGMENT_FILTER: {
        "Segments": ("RichInt", 0),
        "Preset": ("RichString", None),
        "CurvatureMethod": ("RichString", None),
        "Attribute": ("RichString", "segment"),
        "SplitLayers": ("RichBool", False),
        "Color": ("RichBool", True),
        "Quality": ("RichBool", True),
        "Repair": ("RichBool", True),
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
    """A parsed and validated script.

    Attributes
    ----------
    path : str
    steps : list of Step
    base_dir : str, where relative names resolve and the script may write.
    overwrite : bool, whether it may replace existing files.
    """

    path: str
    steps: list
    base_dir: str = ""
    overwrite: bool = False


def _python_name(gui_name):
    """MeshLab GUI filter name -> pymeshlab's old-style function name (its own rule:
    lower case, space / slash / dash -> ``_``, ``().,'":+`` dropped, a Python
    keyword gets a trailing ``_``)."""
    name = re.sub(r"[ /-]", "_", gui_name.lower())
    name = re.sub(r"[().,'\":+]+", "", name)
    return name + "_" if keyword.iskeyword(name) else name


_NATIVE: dict = {}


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


def _native_defaults(name):
    """pymeshlab's parameter names and default values of a native filter ({} if unknown)."""
    t = _native_tables()
    if name not in t["params"]:
        try:
            with _quiet_stdout():  # some filters print while listing their parameters
                t["params"][name] = dict(t["probe"].filter_parameter_values(name))
        except Exception:  # some filters need several meshes or rasters to list parameters
            t["params"][name] = None
    return t["params"][name] or {}


def _native_params(name):
    """Set of pymeshlab parameter names of a native filter, or None if it cannot be listed."""
    _native_defaults(name)
    params = _native_tables()["params"][name]
    return None if params is None else set(params)


def _resolve_native(gui_name):
    """(pymeshlab function name or None, whether pymeshlab must confirm the GUI name).

    pymeshlab finds a script's filters by their MeshLab GUI names; its table of
    old-style names (``keys.txt``) maps most of them to today's function names.
    MeshLab renamed a few GUI names after that table was written (a typo fixed:
    "Re-Orient all faces coherently", old name ``..._coherentely``), and newer
    filters are not in it: those are matched to the closest old name for
    parameter checking, and confirmed by :func:`_pymeshlab_knows`.
    """
    t = _native_tables()
    old = _python_name(gui_name)
    new = t["mapping"].get(old, old)
    if new in t["names"]:
        return new, False
    close = difflib.get_close_matches(old, list(t["mapping"]), n=1, cutoff=0.93)
    if close and t["mapping"][close[0]] in t["names"]:
        return t["mapping"][close[0]], True
    return None, True


_PROBE = r"""
import os, sys, tempfile
from xml.sax.saxutils import quoteattr
import pymeshlab
ms = pymeshlab.MeshSet()
ms.create_tetrahedron()
fd, path = tempfile.mkstemp(suffix=".mlx")
with os.fdopen(fd, "w", encoding="utf-8") as fh:
    fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name=" + quoteattr(sys.argv[1])
             + "/>\n</FilterScript>\n")
ms.load_filter_script(path)
os.remove(path)
try:
    ms.apply_filter_script()
except Exception as exc:
    if "Something really bad happened" in str(exc):
        sys.exit(17)
"""


#: Run in a child: each named pymeshlab filter once on a sphere, and print the MeshLab name
#: pymeshlab's own recording gives it (one JSON line per filter that ran).
_GUI_NAME_PROBE = r"""
import json, os, re, sys, tempfile
import pymeshlab
with tempfile.TemporaryDirectory() as work:
    os.chdir(work)  # a filter that writes files writes them here, and they go with it
    for name in sys.argv[1:]:
        ms = pymeshlab.MeshSet()
        ms.create_sphere(subdiv=2)
        try:
            ms.apply_filter(name)
            ms.save_filter_script("rec.mlx")
        except Exception:
            continue
        found = re.findall(r'<filter name="([^"]+)"', open("rec.mlx", encoding="utf-8").read())
        if len(found) >= 2:
            print(json.dumps([name, found[-1]]), flush=True)
    os.chdir(os.path.dirname(work))
"""


def _gui_names(python_names, timeout=30.0):
    """{pymeshlab function name: MeshLab's name of the filter} for those that run on a sphere
    with their defaults (asked in a child process; the others are left out)."""
    import json
    import subprocess
    import sys

    if not python_names:
        return {}
    try:
        out = subprocess.run([sys.executable, "-c", _GUI_NAME_PROBE, *python_names],
                             capture_output=True, text=True, timeout=timeout,
                             stdin=subprocess.DEVNULL).stdout
    except subprocess.TimeoutExpired as exc:  # keep what was found before the slow one
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    names = {}
    for line in out.splitlines():
        try:
            py, gui = json.loads(line)
        except ValueError:
            continue
        names[py] = gui
    return names


def _python_function_name(name):
    """The pymeshlab function ``name`` is, if it is one's Python name (today's or the old
    one), else None: a script must name a filter as MeshLab does."""
    t = _native_tables()
    if not re.fullmatch(r"[a-z0-9_]+", name):
        return None
    new = t["mapping"].get(name, name)
    return new if new in t["names"] else None


@functools.lru_cache(maxsize=None)
def _pymeshlab_knows(gui_name, timeout=30.0):
    """Whether pymeshlab's script runner finds a filter of this GUI name.

    Asked once per name and process (a property of the installed pymeshlab): a
    script using the same filter twice, or loaded again, costs no second probe.

    Asked in a fresh interpreter: the filter is run once with its defaults on
    a tetrahedron there (an unknown name fails before anything runs, with
    pymeshlab's "Something really bad happened"). A filter that errors on the
    tetrahedron, is slow or aborts that process was found, so it counts as known.
    """
    import subprocess
    import sys

    try:
        res = subprocess.run([sys.executable, "-c", _PROBE, gui_name], capture_output=True,
                             timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return True
    return res.returncode != 17


_BOOL = {"true": True, "false": False, "1": True, "0": False}


#: MeshLab's type names of file parameters (``RichFileOpen`` is the C++ class's older
#: spelling; MeshLab and pymeshlab write ``RichOpenFile`` in scripts).
OPEN_TYPES = ("RichOpenFile", "RichFileOpen")
SAVE_TYPES = ("RichSaveFile", "RichFileSave")

#: The native parameters that name files, by pymeshlab filter and parameter name, with the
#: type pymeshlab runs them by whatever type a script writes (pymeshlab takes a value by the
#: parameter's own type: ``NXS Build``'s ``output_file`` written as ``RichString`` still writes
#: that file). Read from MeshLab's filter sources of the installed pymeshlab (``RichFileOpen`` /
#: ``RichFileSave`` parameters, and the ``RichString`` ones its code opens or writes as a file);
#: ``tests/test_mlx_files.py`` checks the table against pymeshlab's own recording where a
#: filter can run on a probe mesh.
NATIVE_FILE_PARAMS = {
    ("nxs_build", "input_file"): "RichOpenFile",
    ("nxs_build", "output_file"): "RichSaveFile",
    ("nxs_compress", "input_file"): "RichOpenFile",
    ("nxs_compress", "output_file"): "RichSaveFile",
    ("save_snapshot", "imagefilename"): "RichSaveFile",
    ("set_texture_per_mesh", "textname"): "RichOpenFile",
    ("load_active_raster_cameras", "importfile"): "RichOpenFile",
    ("save_active_raster_cameras", "newname"): "RichSaveFile",
    ("compute_color_from_scalar_using_transfer_function_per_vertex", "csvfilename"):
        "RichOpenFile",
}


#: Types whose value MeshLab writes as several attributes instead of ``value``.
_COMPOUND = {
    "RichPosition": ("x", "y", "z"), "RichDirection": ("x", "y", "z"),
    "RichPoint3f": ("x", "y", "z"), "RichColor": ("r", "g", "b", "a"),
    "RichMatrix44f": tuple(f"val{i}" for i in range(16)),
}


def _check_value(step, pname, attrs, ptype, base_dir, errors):
    value = attrs.get("value")
    line = attrs["line"]
    where = f"line {line}: filter {step.name!r} parameter {pname!r}"
    parts = _COMPOUND.get(attrs.get("type") or ptype)
    if value is None and parts:
        missing = [k for k in parts if k not in attrs]
        if missing:
            errors.append(f"{where}: missing attribute(s) {', '.join(missing)}")
            return
        try:
            [float(attrs[k]) for k in parts]
        except ValueError:
            errors.append(f"{where}: {', '.join(parts)} must be numbers")
        return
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
        elif ptype in OPEN_TYPES:
            path = value if os.path.isabs(value) else os.path.join(base_dir, value)
            if not os.path.exists(path):
                raise ValueError(f"file {path} does not exist")
        elif ptype in SAVE_TYPES:
            if not value:
                raise ValueError("empty file name")
    except ValueError as exc:
        errors.append(f"{where}: value {value!r} is not a valid {ptype} ({exc})")


def parse_script(text: str, path: PathLike = "<script>") -> list[Step]:
    """Parse MLX text into steps (no validation of names).

    Raises
    ------
    ScriptError on malformed XML or a document that is not a FilterScript.
    """
    steps = []
    stack = []
    root: dict = {}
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


def _python_param(name, valid):
    """pymeshlab's keyword for an MLX parameter name, as MeshLab writes it
    (``stepSmoothNum`` -> ``stepsmoothnum``; ``lambda`` -> ``lambda_``, a Python keyword)."""
    low = name.lower()
    if valid is None or low in valid:
        return low
    if keyword.iskeyword(low) and low + "_" in valid:
        return low + "_"
    return None


def _rich_type_of(value):
    """The MLX type MeshLab would write for a pymeshlab parameter's default value."""
    if isinstance(value, bool):
        return "RichBool"
    if isinstance(value, int):
        return "RichInt"
    if isinstance(value, float):
        return "RichFloat"
    if isinstance(value, str):
        return "RichString or RichEnum"
    return {"PercentageValue": "RichAbsPerc", "PureValue": "RichFloat",
            "Color": "RichColor"}.get(type(value).__name__, "the filter's own type")


class WriteRules:
    """Where a script may write: inside ``base_dir`` (after resolving symlinks),
    into a folder that exists, never twice to one file, and over an existing
    file only with ``overwrite``."""

    def __init__(self, base_dir, overwrite=False):
        self.base = os.path.realpath(base_dir)
        self.overwrite = overwrite
        self.claimed = {}

    def check(self, path, where):
        """The absolute path to write, or raise ScriptError saying why not."""
        target = path if os.path.isabs(path) else os.path.join(self.base, path)
        folder = os.path.realpath(os.path.dirname(os.path.abspath(target)))
        real = os.path.join(folder, os.path.basename(target))
        if os.path.commonpath([real, self.base]) != self.base:
            raise ScriptError(f"{where}: {path!r} is outside the output folder {self.base}; "
                              "scripts may write only inside OUT's folder")
        if not os.path.isdir(folder):
            raise ScriptError(f"{where}: folder {folder} does not exist (scripts do not create "
                              "folders)")
        if os.path.islink(real) or os.path.isdir(real):
            raise ScriptError(f"{where}: {real} is a link or a folder, not a file to write")
        if os.path.exists(real) and not self.overwrite:
            raise ScriptError(f"{where}: {real} exists; pass --overwrite (overwrite=True) to "
                              "let the script replace it")
        if real in self.claimed:
            raise ScriptError(f"{where}: {real} is also written by {self.claimed[real]}")
        self.claimed[real] = where
        return real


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


def _check_segment_step(step, errors):
    """Values of a segmentation step, checked as the run will use them; each problem is
    reported at its parameter's line."""
    from ..core.presets import PRESETS, resolve_options
    from .curvature_methods import resolve_curvature_method

    spec = PACKAGE_FILTERS[SEGMENT_FILTER]
    p, line = {}, {}
    for k, a in step.params.items():
        if k not in spec or "value" not in a:
            continue  # an unknown name is reported by the name check; the others go on
        try:
            p[k] = _value(a, spec[k][0])
        except (ValueError, KeyError):
            continue  # reported by the type check
        line[k] = a["line"]

    def where(k):
        return f"line {line.get(k, step.line)}: filter {step.name!r}"

    if p.get("Segments", 0) < 0:
        errors.append(f"{where('Segments')}: Segments must be >= 0 (0 = automatic), "
                      f"got {p['Segments']}")
    if "Seed" in p and not (isinstance(p["Seed"], int) and 0 <= p["Seed"] < 2 ** 32):
        errors.append(f"{where('Seed')}: Seed must be between 0 and 2**32 - 1, got {p['Seed']}")
    preset = p.get("Preset") or None
    if preset is not None and preset not in PRESETS:
        errors.append(f"{where('Preset')}: unknown Preset {preset!r}; choose one of "
                      f"{sorted(PRESETS)}")
        return
    if p.get("CurvatureMethod"):
        try:
            resolve_curvature_method(p["CurvatureMethod"])
        except ParameterError as exc:
            errors.append(f"{where('CurvatureMethod')}: {exc}")
    attr = p.get("Attribute", "segment")
    if not _IDENT.match(str(attr)):
        errors.append(f"{where('Attribute')}: Attribute {attr!r} must be a muparser identifier "
                      "(letters, digits, underscore; not starting with a digit)")
    for k in [k for k in p if k in OPTION_DOCS]:
        try:
            resolve_options(preset or "default", {k: p[k]})
        except ParameterError as exc:
            errors.append(f"{where(k)}: {exc}")


_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def load_script(path: PathLike, base_dir: PathLike | None = None,
                overwrite: bool = False) -> FilterScript:
    """Read and validate an MLX script; nothing is executed.

    Everything the run will need is checked here: filter names, parameter
    names (native ones as MeshLab writes them), value types, the values of
    the package's filters, input files, and every file the script will write
    (see :class:`WriteRules`).

    Parameters
    ----------
    path : str, the ``.mlx`` file.
    base_dir : str, folder for relative file names and the only place the
        script may write (default: the script's folder).
    overwrite : bool, let the script replace existing files.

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
    base_dir = os.path.abspath(base_dir or os.path.dirname(os.path.abspath(path)))
    steps = parse_script(text, path)
    errors: list = []
    rules = WriteRules(base_dir, overwrite)
    for step in steps:
        if step.name in PACKAGE_FILTERS:
            _check_package_step(step, base_dir, rules, errors)
            continue
        python_name = _python_function_name(step.name)
        if python_name is not None:
            gui = _gui_names([python_name]).get(python_name)
            errors.append(f"line {step.line}: {step.name!r} is pymeshlab's Python name of a "
                          "filter; a script names filters as MeshLab does"
                          + (f": {gui!r}" if gui else " (its Filters menu)")
                          + " (pymeshlab's script runner finds no filter by a Python name)")
            continue
        native, confirm = _resolve_native(step.name)
        if confirm and not _pymeshlab_knows(step.name):
            native = None
        elif confirm and native is None:
            # pymeshlab runs it, but its parameters cannot be listed from Python:
            # values are checked by their declared types only.
            step.native = ""
            for pname, attrs in step.params.items():
                if not attrs.get("type"):
                    errors.append(f"line {attrs['line']}: filter {step.name!r} parameter "
                                  f"{pname!r} has no type attribute")
                else:
                    _check_value(step, pname, attrs, attrs["type"], base_dir, errors)
                    _bind_file_value(attrs, rules, base_dir, errors)
            step.xml = _serialize(step)
            continue
        if native is None:
            known = list(PACKAGE_FILTERS)
            table = _native_tables()["mapping"]
            close = [table[c] for c in difflib.get_close_matches(_python_name(step.name),
                                                                 list(table), n=3)]
            # Suggest what a script may use: MeshLab's names, as pymeshlab records them.
            gui = _gui_names(close)
            named = [repr(gui[c]) for c in close if c in gui]
            errors.append(f"line {step.line}: unknown filter {step.name!r}"
                          + (f" (did you mean {' or '.join(named)}?)" if named else "")
                          + f"; package filters: {', '.join(known)}; native filters are MeshLab's "
                            "GUI names as saved by MeshLab or pymeshlab's save_filter_script")
            continue
        step.native = native
        valid = _native_params(native)
        for pname, attrs in step.params.items():
            py = _python_param(pname, valid)
            if py is None:
                close = difflib.get_close_matches(pname.lower(), sorted(valid), n=3)
                errors.append(f"line {attrs['line']}: filter {step.name!r} has no parameter "
                              f"{pname!r}" + (f" (did you mean {', '.join(close)}?)" if close else "")
                              + f"; valid: {', '.join(sorted(valid)) or 'none'}")
                continue
            if not attrs.get("type"):
                default = _native_defaults(native).get(py)
                errors.append(f"line {attrs['line']}: filter {step.name!r} parameter {pname!r} "
                              f"has no type attribute (pymeshlab would silently ignore its value); "
                              f"add type=\"{_rich_type_of(default)}\" as MeshLab writes it")
                continue
            real_type = NATIVE_FILE_PARAMS.get((native, py))
            if real_type and attrs["type"] != real_type:
                # The parameter's own type decides what pymeshlab does with the value,
                # not the type the script claims: check it (and write it) as what it is.
                attrs["type"] = real_type
            _check_value(step, pname, attrs, attrs["type"], base_dir, errors)
            _bind_file_value(attrs, rules, base_dir, errors)
        step.xml = _serialize(step)
    if errors:
        errors.sort(key=_line_of)  # in the order of the file
        raise ScriptError(f"{path}: {len(errors)} problem(s), nothing was run:\n  " + "\n  ".join(errors))
    return FilterScript(path, steps, base_dir, overwrite)


def _line_of(message):
    match = re.match(r"line (\d+)", message)
    return int(match.group(1)) if match else 0


def _bind_file_value(attrs, rules, base_dir, errors):
    """A native file parameter's value as the absolute path pymeshlab will use.

    pymeshlab would resolve a relative name against the working directory; it is given
    the path the write rules checked (outputs) or resolved against ``base_dir`` (inputs).
    """
    if not attrs.get("value"):
        return
    if attrs["type"] in SAVE_TYPES:
        try:
            attrs["value"] = rules.check(attrs["value"], f"line {attrs['line']}")
        except ScriptError as exc:
            errors.append(str(exc))
    elif attrs["type"] in OPEN_TYPES:
        attrs["value"] = _resolve(attrs["value"], base_dir)


def _check_package_step(step, base_dir, rules, errors):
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
    if step.name == SEGMENT_FILTER:
        _check_segment_step(step, errors)
    elif "FileName" in step.params and step.params["FileName"].get("value"):
        try:
            rules.check(step.params["FileName"]["value"], f"line {step.line}: {step.name!r}")
        except ScriptError as exc:
            errors.append(str(exc))
    elif step.name == "Save Segment Layers":
        pattern = step.params.get("Pattern", {}).get("value", PACKAGE_FILTERS[step.name]["Pattern"][1])
        try:
            check_pattern(pattern)
        except ValueError as exc:
            errors.append(f"line {step.line}: {step.name!r} Pattern {exc}")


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


def _flush_c_stdout():
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not on Linux/macOS)
        pass


class _quiet_stdout:
    """Keep C-level stdout and stderr (file descriptors 1 and 2) of a block off the
    terminal; what was printed is ``.text`` afterwards (pymeshlab writes its chatter and
    its warnings there)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = [os.dup(1), os.dup(2)]
        self.sink = tempfile.TemporaryFile()
        os.dup2(self.sink.fileno(), 1)
        os.dup2(self.sink.fileno(), 2)
        self.text = ""
        return self

    def __exit__(self, *exc):
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        _flush_c_stdout()  # what the buffers hold belongs to the block
        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)
        self.sink.seek(0)
        self.text = self.sink.read(1 << 20).decode("utf-8", "replace")
        self.sink.close()
        return False


def _resolve(path, base_dir):
    return path if os.path.isabs(path) else os.path.join(base_dir, path)


def run_script(script: FilterScript, ms: pymeshlab.MeshSet, base_dir: PathLike | None = None,
               progress: Progress | None = None, overwrite: bool | None = None,
               threads: int | None = 1, hard_signals: bool = False) -> list:
    """Execute a validated script on ``ms``.

    Parameters
    ----------
    script : FilterScript (from :func:`load_script`) or a path.
    ms : pymeshlab.MeshSet, must hold at least one mesh.
    base_dir : str, folder for relative output names and the only place the
        script may write (default: the script's ``base_dir``).
    progress : callable(done, total), optional.
    overwrite : bool, let save steps replace files (default: as validated).
    threads : int or None, BLAS threads during segmentation steps.
    hard_signals : bool, let SIGTERM and SIGINT end the process at once while a native
        filter runs (pymeshlab does not return to Python until the filter is done, so a
        Python handler would wait for it: a 2e9-step smoothing ignored SIGTERM). For
        command lines; the caller's handlers are restored after each filter.

    Returns
    -------
    list of what each step returned (ApplyResult for segmentations, paths for saves).

    Raises
    ------
    ScriptError naming the line of a filter that failed while running;
    MeshError when the mesh cannot be segmented (the script itself is fine).
    """
    from ..errors import MeshError
    from . import fileio
    from .filter import apply
    from .io import save_meshset

    if not isinstance(script, FilterScript):
        script = load_script(script, base_dir, bool(overwrite))
    base_dir = os.path.abspath(base_dir or script.base_dir)
    overwrite = script.overwrite if overwrite is None else overwrite
    if base_dir != script.base_dir or overwrite != script.overwrite:
        script = load_script(script.path, base_dir, overwrite)  # the write rules of this run
    if ms.mesh_number() == 0:
        raise ScriptError(f"{script.path}: the MeshSet is empty; load a mesh before running a "
                          "script (pymeshlab's apply_filter_script would crash)")
    rules = WriteRules(base_dir, overwrite)
    outputs: list = []
    last = None
    for i, step in enumerate(script.steps):
        where = f"{script.path} line {step.line}: filter {step.name!r}"
        try:
            if step.native is not None:
                with _default_signals(hard_signals):
                    _run_native(ms, step)
                outputs.append(None)
            elif step.name == SEGMENT_FILTER:
                last = apply(ms, **_segment_arguments(step), threads=threads)
                outputs.append(last)
            elif step.name == "Save Segmentation Labels":
                if last is None:
                    raise ScriptError("no segmentation before it in the script")
                out = rules.check(step.params["FileName"]["value"], f"line {step.line}")
                fileio.write_seg(last.segmentation.labels, out, overwrite=overwrite)
                outputs.append(out)
            elif step.name == "Save Current Mesh":
                out = rules.check(step.params["FileName"]["value"], f"line {step.line}")
                save_meshset(ms, out, overwrite=overwrite)
                outputs.append(out)
            elif step.name == "Save Segment Layers":
                if last is None or not last.layer_ids:
                    raise ScriptError("needs a segmentation with SplitLayers=true before it")
                pattern = step.params.get("Pattern", {}).get("value", "{stem}_part{i}.ply")
                current = ms.current_mesh_id()
                stem = os.path.splitext(ms.current_mesh().label() or "mesh")[0]
                names = [rules.check(fill_pattern(pattern, k, stem), f"line {step.line}")
                         for k in range(len(last.layer_ids))]
                # Every layer goes into the folder checked above, even if that folder's path is
                # replaced (by a link elsewhere) while the layers are written: each is written
                # relative to one handle of the folder, opened once.
                with _folder_handle(os.path.dirname(names[0])) as folder:
                    try:
                        for layer, out in zip(last.layer_ids, names):
                            ms.set_current_mesh(layer)
                            save_meshset(ms, os.path.join(folder, os.path.basename(out)),
                                         overwrite=overwrite)
                    finally:
                        ms.set_current_mesh(current)
                outputs.append(names)
        except ScriptError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except FileExistsError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except MeshError as exc:
            raise MeshError(f"{where}: {exc}") from None
        except ParameterError as exc:
            raise ScriptError(f"{where}: {exc}") from None
        except Exception as exc:  # pymeshlab's exceptions do not share a base class
            msg = str(exc).strip().replace("\n", " ")
            raise ScriptError(f"{where} failed: {msg}") from None
        if progress is not None:
            progress(i + 1, len(script.steps))
    return outputs


class _folder_handle:
    """A path that names one folder for as long as the block runs, whatever its name comes to.

    On Linux, ``/proc/self/fd/N`` of a descriptor of the folder: paths below it resolve through
    the descriptor, not through the folder's name. Elsewhere the folder's own path (checked
    once, so a swap during the block is not caught there).
    """

    def __init__(self, folder):
        self.folder = folder
        self.fd = None

    def __enter__(self):
        self.fd = os.open(self.folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        anchor = f"/proc/self/fd/{self.fd}"
        try:
            same = os.path.samefile(anchor, self.folder)
        except OSError:
            same = False
        return anchor if same else self.folder

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)
        return False


class _default_signals:
    """SIGTERM and SIGINT at their default action (end the process) for a block, when
    ``enabled`` and in the main thread; the previous handlers come back after it."""

    SIGNALS = ("SIGTERM", "SIGINT")

    def __init__(self, enabled):
        import threading

        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.saved = {}

    def __enter__(self):
        import signal

        if self.enabled:
            for name in self.SIGNALS:
                num = getattr(signal, name)
                self.saved[num] = signal.signal(num, signal.SIG_DFL)
        return self

    def __exit__(self, *exc):
        import signal

        for num, handler in self.saved.items():
            signal.signal(num, handler)
        return False


def _run_native(ms, step):
    """One native filter through pymeshlab's own script machinery (MeshLab's XML syntax)."""
    fd, tmp = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        with open(tmp, "w") as fh:
            fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n" + step.xml + "\n</FilterScript>\n")
        with _quiet_stdout() as printed:  # pymeshlab prints each filter it reads
            ms.clear_filter_script()
            ms.load_filter_script(tmp)
            ms.apply_filter_script()
        chatter = re.compile(r"^(FilterScript|Reading filter with name .*)$")
        for line in printed.text.splitlines():
            if line.strip() and not chatter.match(line.strip()):
                logging.getLogger("meshlab_spectral").info("pymeshlab: %s", line.strip())
        ignored = re.findall(r"parameter (\S+) not required by filter", printed.text)
        if ignored:
            # pymeshlab ran the filter without these values (a name in another case than
            # MeshLab's, say): the result is not what the script asked for.
            raise ScriptError(f"pymeshlab ignored parameter(s) {', '.join(ignored)}: the "
                              "filter ran with its defaults for them; write each name exactly "
                              "as MeshLab does (case matters, e.g. stepSmoothNum)")
    finally:
        os.remove(tmp)


def _segment_arguments(step):
    """Keyword arguments of :func:`~.filter.apply` for a segmentation step."""
    from .curvature import resolve_curvature_method

    spec = PACKAGE_FILTERS[SEGMENT_FILTER]
    p = {k: _value(a, spec[k][0]) for k, a in step.params.items()}
    kw = {k: p.pop(k) for k in list(p) if k in OPTION_DOCS}
    if p.get("Preset"):
        kw["preset"] = p["Preset"]
    if p.get("CurvatureMethod"):
        kw["curvature_method"] = resolve_curvature_method(p["CurvatureMethod"])
    return dict(n_segments=p.get("Segments", 0) or None, attribute=p.get("Attribute", "segment"),
                split_layers=p.get("SplitLayers", False), color=p.get("Color", True),
                quality=p.get("Quality", True), repair=p.get("Repair", True),
                seed=p.get("Seed", 0), **kw)


def segment_filter_xml(n_segments: int | None = None, preset: str | None = None, **params) -> str:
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


def compose(path: PathLike, *parts: str | PathLike) -> None:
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
