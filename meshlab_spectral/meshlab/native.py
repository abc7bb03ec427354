"""The segmentation as one more pymeshlab filter: a ``MeshSet`` method, and script drop-ins.

pymeshlab binds every compiled MeshLab filter as a ``MeshSet`` method
(``setattr(MeshSet, name, bind_function(name))`` over ``filter_list()``);
Python code cannot add a compiled filter, so :func:`register` binds this
package's filter the same way::

    import pymeshlab, meshlab_spectral
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh("bunny.ply")
    out = ms.compute_segmentation_by_spectral_shape_index_per_face(segments=6)
    out["segments"], out["attribute"]          # 6, 'segment'
    ms.compute_selection_by_condition_per_face(condselect="segment == 2")

The name follows pymeshlab's ``compute_<what>_by_<method>_per_<element>``
habit and its parameters are lowercase words as in pymeshlab
(``curvaturemethod``, ``splitlayers``); preset options keep their names.
Registration is explicit and idempotent, refuses to replace anything
pymeshlab defines, and happens by itself when ``meshlab_spectral`` is
imported after pymeshlab or the first time the package uses pymeshlab.

pymeshlab's ``apply_filter``, ``load_filter_script`` and
``apply_filter_script`` only know compiled filters; :func:`apply_filter`,
:func:`load_filter_script` and :func:`apply_filter_script` are drop-ins
(``meshlab_spectral.load_filter_script(ms, "chain.mlx")``) that accept the
package's filters too, validating the whole script first (:mod:`.mlx`).
"""

from __future__ import annotations

import operator
import os
import weakref

from ..core.presets import DEFAULT_PRESET, OPTION_DOCS
from ..errors import ParameterError, ScriptError

__all__ = ["FILTER_NAME", "register", "registered", "apply_filter", "load_filter_script",
           "apply_filter_script", "clear_filter_script"]

FILTER_NAME = "compute_segmentation_by_spectral_shape_index_per_face"

_MARK = "__meshlab_spectral_filter__"


def compute_segmentation_by_spectral_shape_index_per_face(
        self, segments=0, preset=DEFAULT_PRESET, curvaturemethod="Discrete",
        attribute="segment", splitlayers=False, color=True, quality=True, repair=True,
        seed=0, **options):
    """Spectral Shape Index Segmentation (meshlab-spectral): segment the current mesh.

    Writes face quality = segment id, a face colour per segment and the face
    custom attributes ``segment`` (id), ``segment_si`` and
    ``segment_curvedness`` (the next free names ``segment_2``, ... on a second
    run), so native filters can select by ``fq`` or by name next.

    Parameters
    ----------
    segments : int, number of parts; 0 lets the stopping rule decide.
    preset : str, "default" or "paper" (the published method).
    curvaturemethod : str, pymeshlab curvature method or short name ("discrete", "quadric", ...).
    attribute : str, base name of the custom attributes.
    splitlayers : bool, also add one layer per segment.
    color, quality : bool, write face colour / face quality.
    repair : bool, False refuses a mesh with defects instead of repairing a working copy.
    seed : int, seed of the random start vectors.
    **options : preset options by name (``concavity=20``, ``min_fraction=0.01``, ...).

    Returns
    -------
    dict with ``segments`` (int), ``attribute``, ``shape_index_attribute``,
    ``curvedness_attribute`` (str), ``layer_ids`` (list of int), ``notes``
    (list of str: what was repaired).
    """
    from .curvature import resolve_curvature_method
    from .filter import apply

    unknown = sorted(set(options) - set(OPTION_DOCS))
    if unknown:
        raise ParameterError(f"{FILTER_NAME}: unknown parameter(s) {unknown}; parameters: segments, "
                             "preset, curvaturemethod, attribute, splitlayers, color, quality, "
                             f"repair, seed, and the preset options {sorted(OPTION_DOCS)}")
    try:
        count = -1 if isinstance(segments, bool) else operator.index(segments)  # numpy ints too
    except TypeError:
        count = -1
    if count < 0:
        raise ParameterError(f"{FILTER_NAME}: segments must be an integer >= 0 (0 = automatic), "
                             f"got {segments!r}")
    segments = count
    res = apply(self, n_segments=segments or None, preset=preset,
                curvature_method=resolve_curvature_method(curvaturemethod), attribute=attribute,
                split_layers=splitlayers, color=color, quality=quality, repair=repair, seed=seed,
                **options)
    return {"segments": res.segmentation.n_segments, "attribute": res.attributes["label"],
            "shape_index_attribute": res.attributes["shape_index"],
            "curvedness_attribute": res.attributes["curvedness"], "layer_ids": list(res.layer_ids),
            "notes": list(res.segmentation.notes)}


setattr(compute_segmentation_by_spectral_shape_index_per_face, _MARK, True)

#: Methods this module adds to ``pymeshlab.MeshSet``.
FILTERS = {FILTER_NAME: compute_segmentation_by_spectral_shape_index_per_face}


def register():
    """Add the package's filters to ``pymeshlab.MeshSet`` (idempotent).

    Returns
    -------
    list of str, the method names.

    Raises
    ------
    ParameterError if pymeshlab itself already has a method of that name
    (the package never shadows a pymeshlab name).
    """
    import pymeshlab

    for name, func in FILTERS.items():
        current = getattr(pymeshlab.MeshSet, name, None)
        if current is not None and not getattr(current, _MARK, False):
            raise ParameterError(f"pymeshlab.MeshSet already has {name!r}; not replacing it")
        if name in set(pymeshlab.filter_list()):
            raise ParameterError(f"pymeshlab has a filter named {name!r}; not replacing it")
        setattr(pymeshlab.MeshSet, name, func)
    return list(FILTERS)


def registered():
    """Whether the package's filters are bound on ``pymeshlab.MeshSet``."""
    import pymeshlab

    return all(getattr(getattr(pymeshlab.MeshSet, n, None), _MARK, False) for n in FILTERS)


def apply_filter(ms, filter_name, **kwargs):
    """``ms.apply_filter(filter_name, **kwargs)`` that also knows the package's filters.

    Returns what the filter returns (a dict, or None like pymeshlab for filters
    that return nothing).
    """
    if filter_name in FILTERS:
        return FILTERS[filter_name](ms, **kwargs)
    res = ms.apply_filter(filter_name, **kwargs)
    return res if res else None


#: Scripts loaded with load_filter_script, per MeshSet (pymeshlab keeps its own the same way).
_SCRIPTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def load_filter_script(ms, path, base_dir=None, overwrite=False):
    """Drop-in for ``ms.load_filter_script(path)`` accepting the package's filters.

    The whole script is validated now (names, parameters, values, files and
    where it may write: inside ``base_dir``, default the script's folder);
    unlike pymeshlab's, a missing or malformed file raises.
    """
    from .mlx import load_script

    _SCRIPTS[ms] = load_script(os.fspath(path), base_dir=base_dir, overwrite=overwrite)


def apply_filter_script(ms):
    """Drop-in for ``ms.apply_filter_script()``: run the script loaded for ``ms``.

    Returns
    -------
    list of what each step returned (see :func:`~.mlx.run_script`).
    """
    from .mlx import run_script

    script = _SCRIPTS.get(ms)
    if script is None:
        raise ScriptError("no filter script loaded for this MeshSet: call "
                          "meshlab_spectral.load_filter_script(ms, path) first")
    return run_script(script, ms)


def clear_filter_script(ms):
    """Drop-in for ``ms.clear_filter_script()``."""
    _SCRIPTS.pop(ms, None)
