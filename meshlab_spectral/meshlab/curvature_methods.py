"""The names of pymeshlab's curvature methods, without importing numpy or pymeshlab.

The command line builds its parser from these names; importing them must stay cheap
(``meshlab-spectral --version`` should not load numpy).
"""

from __future__ import annotations

from ..errors import ParameterError

__all__ = ["CURVATURE_METHODS", "DEFAULT_CURVATURE_METHOD", "resolve_curvature_method"]

#: pymeshlab's principal-curvature methods plus "Discrete" (Meyer et al.'s
#: mean/Gaussian curvature filter, k = H +- sqrt(H^2 - K)).
CURVATURE_METHODS = (
    "Quadric Fitting",
    "Taubin approximation",
    "Normal Cycles",
    "Scale Dependent Quadric Fitting",
    "Principal Component Analysis",
    "Discrete",
)


#: Chosen by measurement (docs/method.md "Curvature"): accurate on analytic shapes,
#: one filter run for both curvatures, and it ran on all 190 PSB development
#: meshes, while "Quadric Fitting" aborts the whole process (double free
#: inside pymeshlab) on two of them (302, 327).
DEFAULT_CURVATURE_METHOD = "Discrete"


_ALIASES = {
    "quadric": "Quadric Fitting", "qf": "Quadric Fitting",
    "taubin": "Taubin approximation",
    "normalcycles": "Normal Cycles", "cycles": "Normal Cycles",
    "scaledependent": "Scale Dependent Quadric Fitting", "sdqf": "Scale Dependent Quadric Fitting",
    "pca": "Principal Component Analysis",
    "discrete": "Discrete", "meyer": "Discrete",
}


def _key(name):
    return "".join(ch for ch in str(name).lower() if ch.isalnum())


def resolve_curvature_method(name):
    """The canonical method name for a full name in any case or a short name.

    ``"quadric"`` -> ``"Quadric Fitting"``, ``"sdqf"`` -> ``"Scale Dependent
    Quadric Fitting"``, ``"discrete"``, ``"taubin"``, ``"pca"``, ...

    Raises
    ------
    ParameterError for an unknown name, listing the valid ones.
    """
    key = _key(name)
    for method in CURVATURE_METHODS:
        if _key(method) == key:
            return method
    if key in _ALIASES:
        return _ALIASES[key]
    raise ParameterError(f"unknown curvature method {name!r}; choose one of "
                         f"{list(CURVATURE_METHODS)} or a short name "
                         f"({', '.join(sorted(_ALIASES))})")
