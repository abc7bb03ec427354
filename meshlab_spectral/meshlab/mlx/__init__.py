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

Layout: :mod:`.script` (the steps and the XML), :mod:`.patterns` (file-name
patterns of the segment layers), :mod:`.names` (MeshLab's filter names in the
installed pymeshlab), :mod:`.checks` (:func:`load_script`), :mod:`.runner`
(:func:`run_script`). Each imports only the ones before it.
"""

from ...errors import ScriptError
from .checks import NATIVE_FILE_PARAMS, OPEN_TYPES, SAVE_TYPES, WriteRules, load_script
from .patterns import PATTERN_KEYS, check_pattern, fill_pattern, pattern_could_write
from .runner import run_script
from .script import (PACKAGE_FILTERS, SEGMENT_FILTER, FilterScript, Step, compose,
                     parse_script, segment_filter_xml)

__all__ = ["Step", "FilterScript", "load_script", "parse_script", "run_script", "compose",
           "segment_filter_xml", "SEGMENT_FILTER", "PACKAGE_FILTERS", "check_pattern",
           "fill_pattern", "pattern_could_write", "PATTERN_KEYS", "OPEN_TYPES", "SAVE_TYPES",
           "NATIVE_FILE_PARAMS", "WriteRules", "ScriptError"]



