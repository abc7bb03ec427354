"""MLX scripts as data: the package's filters, the parsed steps, reading and writing the XML."""

from __future__ import annotations

import xml.parsers.expat
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from ...errors import ParameterError, ScriptError
from ...core.presets import OPTION_DOCS

if TYPE_CHECKING:

    from ..._types import PathLike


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
    from .. import fileio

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
