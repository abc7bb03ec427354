"""Validation of a whole script before anything runs: names, parameter values and types, files, and where outputs may be written."""

from __future__ import annotations

import difflib
import keyword
import os
import re
from typing import TYPE_CHECKING

from ...errors import ParameterError, ScriptError
from ...core.presets import OPTION_DOCS

if TYPE_CHECKING:

    from ..._types import PathLike


from .names import _gui_names, _native_defaults, _native_params, _native_tables, _pymeshlab_knows, _python_function_name, _python_name, _resolve_native
from .patterns import check_pattern
from .script import FilterScript, PACKAGE_FILTERS, SEGMENT_FILTER, _REQUIRED, _serialize, parse_script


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


def _check_segment_step(step, errors):
    """Values of a segmentation step, checked as the run will use them; each problem is
    reported at its parameter's line."""
    from ...core.presets import PRESETS, resolve_options
    from ..curvature_methods import resolve_curvature_method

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
        _check_native_params(step, native, base_dir, rules, errors)
        step.xml = _serialize(step)
    if errors:
        errors.sort(key=_line_of)  # in the order of the file
        raise ScriptError(f"{path}: {len(errors)} problem(s), nothing was run:\n  " + "\n  ".join(errors))
    return FilterScript(path, steps, base_dir, overwrite)


def _check_native_params(step, native, base_dir, rules, errors):
    """Every parameter of a native filter step: its name as pymeshlab knows it, a type
    attribute, and its value as that type (file parameters by their real type)."""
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


def _resolve(path, base_dir):
    return path if os.path.isabs(path) else os.path.join(base_dir, path)
