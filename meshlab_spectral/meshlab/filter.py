"""The pymeshlab filter layer: segment the current mesh of a MeshSet and write the result back.

- :func:`segment_meshset` = curvatures (:mod:`.curvature`) + the numerical
  core's :func:`~meshlab_spectral.core.segmentation.segment`.
- :func:`apply` writes the result back into the same mesh, as a MeshLab
  filter would: face quality = segment id, face colour from a fixed palette,
  named face custom attributes, and optionally one layer per segment.

Attribute naming rule
---------------------
pymeshlab can neither overwrite nor delete a custom attribute. A run with
``attribute="segment"`` writes ``segment`` (id), ``segment_si`` (shape index,
-1 on flat faces) and ``segment_curvedness``; if any of these names already
exists on the mesh, the next free base ``segment_2``, ``segment_3``, ... is
used for all three. The names actually used are returned.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.presets import DEFAULT_PRESET, resolve_options
from ..core.repair import prepare_mesh
from ..core.segmentation import Segmentation, segment_prepared
from ..errors import MeshError, ParameterError
from .curvature import (CURVATURE_METHODS, DEFAULT_CURVATURE_METHOD, principal_curvatures,
                        resolve_curvature_method, shape_diameter)
from .io import _exceptions, _pymeshlab, load_meshset, mesh_arrays, save_meshset
from ..core.reprs import ShortRepr

if TYPE_CHECKING:
    import pymeshlab

    from .._types import ArrayLike, NDArray, PathLike, Progress

log = logging.getLogger("meshlab_spectral")

__all__ = [
    "CURVATURE_METHODS",
    "DEFAULT_CURVATURE_METHOD",
    "load_meshset",
    "mesh_arrays",
    "principal_curvatures",
    "segment_meshset",
    "apply",
    "ApplyResult",
    "palette",
    "save_meshset",
]


def _resolve_source(source, name=None):
    """(MeshSet, name for messages) for a MeshSet, a Mesh or a path."""
    pm = _pymeshlab()
    if isinstance(source, pm.MeshSet):
        if source.mesh_number() == 0:
            raise MeshError("MeshSet is empty: load a mesh first")
        label = source.current_mesh().label()
        return source, name or label or f"mesh id {source.current_mesh_id()}"
    if isinstance(source, pm.Mesh):
        ms = pm.MeshSet()
        ms.add_mesh(source)
        return ms, name or source.label() or "input mesh"
    if isinstance(source, (str, os.PathLike)):
        return load_meshset(source), name or os.fspath(source)
    raise TypeError(f"expected a pymeshlab.MeshSet, pymeshlab.Mesh or a path, got {type(source).__name__}")


def segment_meshset(source: pymeshlab.MeshSet | pymeshlab.Mesh | PathLike,
                    n_segments: int | None = None, preset: str = DEFAULT_PRESET, *,
                    curvature_method: str = DEFAULT_CURVATURE_METHOD, repair: bool = True,
                    seed: int = 0, progress: Progress | None = None,
                    face_groups: ArrayLike | None = None, name: str | None = None,
                    threads: int | None = 1, **options) -> Segmentation:
    """Segment the current mesh of a MeshSet (or a Mesh, or a file) without changing it.

    Defects are handled on a working copy (:func:`~meshlab_spectral.core.repair.prepare_mesh`):
    duplicate vertices and unwelded seams are welded, zero-area and duplicate
    faces take a neighbour's label, faces are oriented consistently, and the
    curvature filter runs on a copy split at non-manifold edges (pymeshlab
    refuses those). Every face of the mesh gets a label; ``notes`` says what
    was done.

    Parameters
    ----------
    source : pymeshlab.MeshSet, pymeshlab.Mesh or path
        What to segment: a MeshSet's current mesh, a Mesh, or a mesh file.
    n_segments : int, optional
        Number of parts; None lets the automatic stopping rule decide.
    preset : str
        A key of :data:`meshlab_spectral.PRESETS`.
    curvature_method : str
        One of :data:`CURVATURE_METHODS` or a short name; not run when the preset
        (or ``curvature_scale``) measures the curvature at a fixed scale itself
        (``surface``: its fields come from the dihedral angles).
    repair : bool
        False refuses a mesh with defects instead (strict mode).
    seed : int
        Seed of every random start vector.
    progress : callable, optional
        ``progress(n_done, n_total)`` as parts are made.
    face_groups : (n_faces,) int array, optional
        Faces that share a label (the triangles of one input polygon,
        :attr:`LoadedMesh.face_of_triangle`).
    name : str, optional
        The mesh's name in messages (default: its file name or label).
    threads : int or None
        BLAS threads during the call (see :func:`segment`).
    **options
        Overrides of the preset's values.

    Returns
    -------
    Segmentation
        As :func:`~meshlab_spectral.segment` gives it, with ``timings["curvature"]`` added.

    See Also
    --------
    apply : Segment and write the result into the MeshSet.
    meshlab_spectral.segment : The numerical core on arrays.

    Examples
    --------
    >>> import pymeshlab, meshlab_spectral
    >>> ms = pymeshlab.MeshSet()
    >>> ms.create_torus(hsubdiv=48, vsubdiv=24)
    >>> seg = meshlab_spectral.segment_meshset(ms, 3)
    >>> seg.n_segments, seg.labels.shape
    (3, (2304,))
    >>> ms.current_mesh().has_face_scalar()  # the MeshSet is left as it was
    False
    """
    import time

    ms, name = _resolve_source(source, name)
    v, f = mesh_arrays(ms.current_mesh(), name)
    # The working copy before any filter: pymeshlab's curvature filter aborts the
    # process (double free) on zero-area faces and refuses non-manifold edges.
    t, c = time.perf_counter(), time.process_time()
    prep = prepare_mesh(v, f, name, checksum=False)  # segmented at once, from these arrays
    if not repair and prep.has_defects:
        raise MeshError(f"mesh {name}: " + "; ".join(prep.notes)
                        + " (repair=False / --strict refuses such meshes)")
    t_chk, c_chk = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    k1, k2, filtered = _pymeshlab_curvatures(prep, preset, options, curvature_method, name)
    diameters = _pymeshlab_diameters(prep, resolve_options(preset, options), name)
    t_curv, c_curv = time.perf_counter() - t, time.process_time() - c
    seg = segment_prepared(prep, k1, k2, n_segments=n_segments, preset=preset, seed=seed,
                           name=name, progress=progress, face_groups=face_groups,
                           threads=threads, diameters=diameters, **options)
    if prep.n_nonmanifold_edges and filtered:
        seg.notes.append("pymeshlab's curvature is computed on a copy split at the "
                         "non-manifold edges")
    for note in seg.notes:
        log.info("%s: %s", name, note)
    seg.timings = {"curvature": t_curv, **seg.timings}
    seg.cpu_timings = {"curvature": c_curv, **seg.cpu_timings}
    seg.timings["checks"] += t_chk
    seg.cpu_timings["checks"] += c_chk
    return seg


def _pymeshlab_diameters(prep, params, name):
    """pymeshlab's shape diameter per working vertex when the ``thickness`` option is
    on, else None; a big mesh's on a clustered copy, cells of a quarter of the radius."""
    if not params["thickness"]:
        return None
    assert prep.areas is not None  # (prepare_mesh always sets them, of the vertices x scale)
    radius = params["thickness_scale"] * np.sqrt(float(prep.areas.sum())) / prep.scale
    return shape_diameter(prep.vertices, prep.faces, name,
                          repair=prep.n_nonmanifold_edges > 0, cell=0.25 * radius)


def _pymeshlab_curvatures(prep, preset, options, curvature_method, name):
    """pymeshlab's principal curvatures of the working copy, or zeros when the preset
    does not read them: (k1, k2, whether the filter ran)."""
    resolve_curvature_method(curvature_method)  # a wrong name is an error even when not run
    if resolve_options(preset, options)["curvature_scale"]:
        # The preset measures the surface's curvature itself (from the dihedral
        # angles, at a fixed scale) and never reads pymeshlab's: not running the
        # filter saves its time (4 s of 40 at 2.4M faces) and its failure modes.
        zeros = np.zeros(prep.vertices.shape[0])
        return zeros, zeros, False
    k1, k2 = principal_curvatures(prep.vertices, prep.faces, curvature_method, name=name,
                                  repair=prep.n_nonmanifold_edges > 0)
    return k1, k2, True


_BASE_COLORS = np.array([
    [230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
    [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212],
    [0, 128, 128], [220, 190, 255], [170, 110, 40], [255, 250, 200], [128, 0, 0],
    [170, 255, 195], [128, 128, 0], [255, 215, 180], [0, 0, 128], [128, 128, 128],
], dtype=np.uint8)


def palette(n: int) -> NDArray:
    """Fixed distinguishable colours for labels 0..n-1, shape (n, 3), uint8.

    The first 20 are a hand-picked qualitative set; beyond that hues step by
    the golden angle, so label i always gets the same colour.
    """
    if n <= _BASE_COLORS.shape[0]:
        return _BASE_COLORS[:n].copy()
    extra = np.arange(n - _BASE_COLORS.shape[0])
    h = (extra * 0.618033988749895) % 1.0
    s = 0.55 + 0.35 * ((extra // 7) % 2)
    val = 0.95 - 0.3 * ((extra // 3) % 2)
    i = np.floor(h * 6).astype(int) % 6
    fr = h * 6 - np.floor(h * 6)
    p, q, t = val * (1 - s), val * (1 - fr * s), val * (1 - (1 - fr) * s)
    rgb = np.select([i[:, None] == j for j in range(6)],
                    [np.stack(c, 1) for c in ((val, t, p), (q, val, p), (p, val, t),
                                             (p, q, val), (t, p, val), (val, p, q))])
    return np.concatenate([_BASE_COLORS, np.round(rgb * 255).astype(np.uint8)])


def _lookup_expression(var, values, offset=0):
    """muparser expression mapping integer ``var`` offset..offset+n-1 to ``values``
    (balanced ternaries)."""
    def build(lo, hi):
        if hi - lo == 1:
            return str(int(values[lo]))
        mid = (lo + hi) // 2
        return f"(({var}<{mid + offset})?{build(lo, mid)}:{build(mid, hi)})"
    return build(0, len(values))


#: Labels per colour pass: muparser rejects expressions beyond about 20,000
#: characters ("Caught an unknown exception!" at 1,023 labels in one pass).
COLOR_CHUNK = 512


def _color_faces(ms, label_attribute, colors):
    """Face colour ``colors[label]`` on the current mesh, COLOR_CHUNK labels per pass.

    Each later pass keeps the colour of faces outside its label range (``fr``,
    ``fg``, ``fb`` are the face's current colour), so the user's selection is
    never needed.
    """
    for lo in range(0, colors.shape[0], COLOR_CHUNK):
        chunk = colors[lo:lo + COLOR_CHUNK]
        hi = lo + chunk.shape[0]
        expr = []
        for c, keep in enumerate(("fr", "fg", "fb")):
            lookup = _lookup_expression(label_attribute, chunk[:, c], offset=lo)
            expr.append(lookup if lo == 0 and hi == colors.shape[0] else
                        f"(({label_attribute}>={lo})&&({label_attribute}<{hi}))?{lookup}:{keep}")
        ms.compute_color_by_function_per_face(r=expr[0], g=expr[1], b=expr[2], a="255")


def _has_face_attribute(mesh, name):
    try:
        mesh.face_custom_scalar_attribute_array(name)
    except _exceptions():
        return False
    return True


def free_attribute_base(mesh, base):
    """First of ``base``, ``base_2``, ... whose attribute names are all unused."""
    i = 1
    while True:
        b = base if i == 1 else f"{base}_{i}"
        if not any(_has_face_attribute(mesh, n) for n in (b, f"{b}_si", f"{b}_curvedness")):
            return b
        i += 1


@dataclass(repr=False)
class ApplyResult(ShortRepr):
    """What :func:`apply` did.

    Attributes
    ----------
    segmentation : Segmentation
    attributes : dict, role -> attribute name (``"label"``, ``"shape_index"``, ``"curvedness"``).
    mesh_id : int, the segmented mesh (still the current mesh).
    layer_ids : list of int, ids of the per-segment layers (empty unless ``split_layers``).
    """

    segmentation: Segmentation
    attributes: dict
    mesh_id: int
    layer_ids: list


def apply(ms: pymeshlab.MeshSet, n_segments: int | None = None, preset: str = DEFAULT_PRESET,
          *, attribute: str = "segment", color: bool = True, quality: bool = True,
          split_layers: bool = False, curvature_method: str = DEFAULT_CURVATURE_METHOD,
          repair: bool = True, seed: int = 0, progress: Progress | None = None,
          face_groups: ArrayLike | None = None, name: str | None = None,
          threads: int | None = 1, **options) -> ApplyResult:
    """Segment the current mesh of ``ms`` and write the result back into it.

    Writes face quality = segment id (if ``quality``), face colour from
    :func:`palette` (if ``color``) and face custom attributes named by the
    module's naming rule. Vertex order, vertex colours, normals, textures,
    selection, the other layers and the current mesh id stay as they were.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        Not empty; its current mesh is segmented and written to.
    n_segments : int, optional
        Number of parts; None lets the automatic stopping rule decide.
    preset : str
        A key of :data:`meshlab_spectral.PRESETS`.
    attribute : str
        Base name of the custom attributes.
    color, quality : bool
        What to write besides the custom attributes.
    split_layers : bool
        Also add each segment as a new layer (label ``"{mesh label}_seg{i}"``)
        holding its faces with everything MeshLab keeps per vertex, wedge and
        face (textures and texture coordinates, colours, normals, the face
        quality and colour just written); custom attributes stay on the source.
    curvature_method : str
        As in :func:`segment_meshset`.
    repair : bool
        Strict mode when False.
    seed : int
        Seed of every random start vector.
    progress, face_groups : optional
        Progress callback; faces that share a label.
    name : str, optional
        The mesh's name in messages.
    threads : int or None
        BLAS threads during the call.
    **options
        Overrides of the preset's values.

    Returns
    -------
    ApplyResult
        The segmentation, the names of the attributes written, the mesh and layer ids.

    See Also
    --------
    segment_meshset : The same without writing anything.

    Examples
    --------
    >>> import numpy as np, pymeshlab, meshlab_spectral
    >>> ms = pymeshlab.MeshSet()
    >>> ms.create_torus(hsubdiv=48, vsubdiv=24)
    >>> result = meshlab_spectral.apply(ms, n_segments=3)
    >>> result.attributes["label"]
    'segment'
    >>> np.unique(ms.current_mesh().face_scalar_array()).tolist()
    [0.0, 1.0, 2.0]
    >>> segment_ids = ms.current_mesh().face_custom_scalar_attribute_array("segment")
    >>> np.array_equal(segment_ids, result.segmentation.labels)
    True
    """
    pm = _pymeshlab()
    if not isinstance(ms, pm.MeshSet):
        raise TypeError(f"apply() needs a pymeshlab.MeshSet, got {type(ms).__name__}")
    color, quality, split_layers, repair = (
        _flag(n, v) for n, v in (("color", color), ("quality", quality),
                                 ("split_layers", split_layers), ("repair", repair)))
    if not isinstance(attribute, str) or not attribute or \
            not attribute.replace("_", "a").isalnum() or attribute[0].isdigit():
        raise ParameterError(f"attribute name {attribute!r} must be a muparser identifier "
                             "(letters, digits, underscore; not starting with a digit)")
    seg = segment_meshset(ms, n_segments, preset, curvature_method=curvature_method,
                          repair=repair, seed=seed, progress=progress, face_groups=face_groups,
                          name=name, threads=threads, **options)
    mesh_id = ms.current_mesh_id()
    m = ms.current_mesh()
    base = free_attribute_base(m, attribute)
    names = {"label": base, "shape_index": f"{base}_si", "curvedness": f"{base}_curvedness"}
    labels = seg.labels.astype(np.float64)
    m.add_face_custom_scalar_attribute(labels, names["label"])
    m.add_face_custom_scalar_attribute(np.where(np.isnan(seg.shape_index), -1.0,
                                                seg.shape_index), names["shape_index"])
    m.add_face_custom_scalar_attribute(seg.curvedness, names["curvedness"])
    if quality:
        ms.compute_scalar_by_function_per_face(q=names["label"])
    if color:
        _color_faces(ms, names["label"], palette(seg.n_segments))
    layer_ids = []
    if split_layers:
        layer_ids = _add_segment_layers(ms, seg.labels)
    return ApplyResult(seg, names, mesh_id, layer_ids)


def _flag(name, value):
    """``value`` as a bool, refusing what only looks like one (the string "false" is true)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ParameterError(f"{name} must be True or False, got {value!r}")


def _add_segment_layers(ms, labels):
    """Add one layer per segment of the current mesh; return their ids.

    The layers are cut by MeshLab's own "Move selection to another layer"
    from a temporary copy, so everything per vertex and per wedge comes
    along (textures and texture coordinates, colours, normals, face quality
    and colour), and the source mesh, its selection included, is untouched.
    """
    src = ms.current_mesh_id()
    label = ms.current_mesh().label() or "mesh"
    ms.generate_copy_of_current_mesh()
    tmp = ms.current_mesh_id()
    # A copy carries no custom attributes: the selection needs the labels again.
    ms.current_mesh().add_face_custom_scalar_attribute(labels.astype(np.float64), "segment")
    ids = []
    try:
        for i in range(int(labels.max()) + 1):
            ms.set_current_mesh(tmp)
            ms.compute_selection_by_condition_per_face(condselect=f"segment == {i}")
            ms.generate_from_selected_faces(deleteoriginal=False)
            ms.set_mesh_name(newname=f"{label}_seg{i}")
            ids.append(ms.current_mesh_id())
    finally:
        ms.set_current_mesh(tmp)
        ms.delete_current_mesh()
        ms.set_current_mesh(src)
    return ids

