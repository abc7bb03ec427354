"""meshlab-spectral: 3D mesh segmentation by recursive spectral Cheeger cuts on the shape index.

The numerical core (numpy/scipy, no pymeshlab) takes arrays::

    k1, k2 = meshlab_spectral.principal_curvatures(vertices, faces)
    seg = meshlab_spectral.segment(vertices, faces, k1, k2, n_segments=6)

The pymeshlab layer works on a MeshSet and writes the result back::

    meshlab_spectral.apply(ms, n_segments=6)   # face quality, colour, attributes
    ms.compute_segmentation_by_spectral_shape_index_per_face(segments=6)  # the same, as a filter

Layout (one folder per room, in the order data flows): ``core`` (numerical
core), ``meshlab`` (pymeshlab host layer, MLX scripts, file formats),
``runs`` (batch, process pool), ``views`` (pictures), ``evaluation``
(metrics, benchmark runner), ``cli``. Public names are imported lazily, so
``import meshlab_spectral`` is cheap and never imports pymeshlab.
"""

import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.3.0"

#: Public name -> module that defines it (imported on first use).
_PUBLIC = {
    "segment": "core.segmentation",
    "Segmentation": "core.segmentation",
    "Hierarchy": "core.hierarchy",
    "PRESETS": "core.presets",
    "DEFAULT_PRESET": "core.presets",
    "segment_meshset": "meshlab.filter",
    "apply": "meshlab.filter",
    "load_meshset": "meshlab.io",
    "save_meshset": "meshlab.io",
    "principal_curvatures": "meshlab.curvature",
    "register": "meshlab.native",
    "apply_filter": "meshlab.native",
    "load_filter_script": "meshlab.native",
    "apply_filter_script": "meshlab.native",
    "clear_filter_script": "meshlab.native",
    "MeshError": "errors",
    "ParameterError": "errors",
    "ScriptError": "errors",
}

__all__ = sorted(_PUBLIC) + ["__version__"]


def __getattr__(name):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(f"{__name__}.{_PUBLIC[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_filters():
    try:
        importlib.import_module(f"{__name__}.meshlab.native").register()
    except Exception as exc:  # never break the import of pymeshlab itself
        import warnings

        warnings.warn(f"meshlab_spectral: the MeshSet method was not registered ({exc})")


class _RegisterAfterPymeshlab(importlib.abc.MetaPathFinder):
    """Binds the package's filter on ``pymeshlab.MeshSet`` once pymeshlab is imported,
    whichever of the two is imported first (the one place the method is registered)."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "pymeshlab":
            return None
        sys.meta_path.remove(self)  # find pymeshlab's own spec, once
        spec = importlib.util.find_spec("pymeshlab")
        if spec is None or spec.loader is None:
            return spec
        loader_exec = spec.loader.exec_module

        def exec_module(module):
            loader_exec(module)
            _register_filters()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


if sys.modules.get("pymeshlab") is not None:
    _register_filters()  # imported after pymeshlab: bind it now (cheap: pymeshlab is loaded)
elif not any(isinstance(f, _RegisterAfterPymeshlab) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterPymeshlab())


def __dir__():
    return sorted(__all__ + ["cli", "core", "errors", "evaluation", "meshlab", "runs", "views"])
