"""Named parameter sets of the segmenter.

``paper`` is the method of Rajaallah, Herouane, Moumoun & Gadi (2014) as
published: weights 0.1 / 1 by the hyperbolic shape-index band, degree
volumes, two eigenvectors (a 2-way cut), row normalisation, the normalized
Cheeger sweep, and recursion on the largest part. Its values must never
change: other presets are added beside it.
"""

from __future__ import annotations

import math
import numbers
from types import MappingProxyType

from ..errors import ParameterError

__all__ = ["PRESETS", "DEFAULT_PRESET", "resolve_options", "OPTION_DOCS"]

#: Every option, its meaning, for --help and error messages.
OPTION_DOCS = {
    "curvature_scale": "measure the curvature of the surface averaged over this radius, as a fraction of sqrt(surface area), from the edges' dihedral angles (0 = the input's per-vertex curvatures, the paper)",
    "thickness": "strength of the thickness factor: a link's weight times exp(-thickness x the change of the log shape diameter over thickness_scale), so a part whose thickness differs from its neighbour's (a leg, an arm) has a boundary where no crease marks it (0 = off; needs per-vertex shape diameters: pymeshlab's filter computes them in segment_meshset)",
    "thickness_scale": "the radius, as a fraction of sqrt(surface area), over which the log shape diameter is averaged for the thickness factor",
    "bend_scale": "concavity reads the more concave of the edge's dihedral angle and the concave bend of the surface across the edge over this radius (fraction of sqrt(area)), so a crease spread over many small edges counts as one sharp edge (0 = the edge's angle alone)",
    "flat_threshold": "a face is flat (no shape index) when curvedness * average radius < this",
    "band": "hyperbolic shape-index band (lo, hi]",
    "band_rule": "how two faces' shape indices are read: both | either | mean | none",
    "band_weight": "similarity of a pair in the band (the paper's 0.1)",
    "band_curvedness": "(lo, hi) in curvedness x average radius: a pair in the band takes band_weight in full only when it is curved at least hi, not at all at lo or less (a wrinkle is a weak saddle, a neck a strong one); null = always in full (the paper)",
    "concavity": "strength of the dihedral-angle factor on concave edges (0 = off)",
    "sharp_angle": "degrees: an edge at least this bent, and 3x more than the other edges of its faces that are bent less, is a sharp CAD crease (0 = off)",
    "sharp_weight": "factor on the similarity of a sharp CAD crease",
    "sharp_line": "a sharp crease counts only on a line of sharp edges at least this long, in average radii of the surface (0 = every sharp edge)",
    "edge_length": "weight pairs by the shared edge's length",
    "volume": "what a part weighs: degree (weighted degree, the paper) | area (surface area: embedding mass, sweep volume, minimum part, scores, equal-area aggregates; lengths in a fixed fraction of sqrt(area))",
    "balance": "exponent p of cut / (min vol^p * total^(1-p)); 1 = normalized Cheeger ratio",
    "n_vectors": "eigenvectors in the embedding (2 = one 2-way cut)",
    "normalize_rows": "Ng-Jordan-Weiss row normalisation of the embedding",
    "multi_sweep": "sweep every embedding column and keep the best cut",
    "directions": "with multi_sweep, also sweep along this many fixed directions of the embedding (combinations of its eigenvectors), so the best cut does not depend on how eigenvectors of nearly equal eigenvalues turned (0 = the eigenvectors only)",
    "consensus": "with one_hierarchy and coarsening: build the hierarchy on this many coarsenings (tie-breaks of the matching; the finer rounds shared) and keep the medoid, the one that agrees most with the others over levels 2-8 (area-weighted Rand index), so which near-tied cut wins does not follow one coarsening's noise (1 = one coarsening)",
    "near_tie": "cuts whose ratio is within this fraction of the cheapest are tied, within a part and between parts: the one with the larger smaller side wins (0 = the cheapest)",
    "split_order": "which part to split next: faces | area | cheeger (the lowest ratio) | significance (the lowest significance, also which cut of a part: needs significance)",
    "forced_score": "target count: a leaf whose best cut scores above this has no natural boundary (forced cut)",
    "forced_balance": "balance exponent of forced cuts (null = off): favours cutting off small pieces",
    "min_fraction": "smallest part a cut may create, as a fraction of the mesh's faces (of its area with volume=area)",
    "max_score": "automatic stopping: a cut is natural while ratio * sqrt(size) <= this (size: faces, or area fraction with volume=area)",
    "significance": "automatic stopping by significance: exponents (c, s); a split, forced ones included, is natural while score * crease^c * (smaller side's share of the area)^-s <= max_significance (crease: the mean similarity factor along the cut, 1 through smooth surface), so a cut through a thin part's smooth middle or one that cuts off a speck is not a reason to go on (null = score <= max_score, natural cuts only)",
    "max_significance": "the threshold of the significance rule",
    "rank_exponents": "with split_order=significance: exponents (c, s) of score * crease^c * share^-s that rank the cuts, between parts and between the columns' cuts of a part (lowest first)",
    "stop_rule": "automatic stopping: first (stop at the first unnatural cut, in split order) | skip (pass over that part, go on with the others)",
    "max_segments": "cap on the number of segments in automatic mode (finer levels are still recorded)",
    "solver": "eigensolver: auto | dense | eigsh | lobpcg",
    "link_components": "link faces around non-manifold edges, nearby components and specks (see proximity, speck_fraction)",
    "proximity": "link faces of different components closer than this fraction of the average radius",
    "speck_fraction": "components below this fraction of the area hold on to their nearest neighbour (never a part)",
    "coarsen": "solve on a graph coarsened to about this many aggregates (0 = off)",
    "coarsen_above": "coarsen only meshes with more faces than this",
    "coarsen_by": "what the aggregates are equal in: faces (heavy-edge matching to a count) | area (no aggregate above 1.5x the mean area, so a finely meshed region gets no more of them; always so with volume=area)",
    "refine_rounds": "rounds of greedy boundary smoothing after the recursion (0 = off)",
    "min_fragment_fraction": "automatic mode: no part smaller than this fraction of the area (faces with volume=degree)",
    "one_hierarchy": "one hierarchy for every count: natural cuts first, then forced ones; the automatic mode stops at the first split that is not natural (stop_rule is not read), and a count K gives exactly its level K",
    "explore": "automatic mode: also record the cuts scoring up to this x max_score, for finer levels (1 = none)",
}

_PRESETS = {
    "paper": dict(
        curvature_scale=0.0,
        bend_scale=0.0,
        thickness=0.0,
        thickness_scale=0.02,
        flat_threshold=0.05,
        band=(0.25, 0.5),
        band_rule="both",
        band_weight=0.1,
        band_curvedness=None,
        concavity=0.0,
        sharp_angle=0.0,
        sharp_weight=1.0,
        sharp_line=0.0,
        edge_length=False,
        volume="degree",
        balance=1.0,
        n_vectors=2,
        normalize_rows=True,
        multi_sweep=False,
        near_tie=0.0,
        directions=0,
        consensus=1,
        split_order="faces",
        min_fraction=0.0,
        max_score=0.15,
        significance=None,
        max_significance=math.inf,
        rank_exponents=None,
        stop_rule="skip",
        forced_score=0.17,
        forced_balance=None,
        max_segments=64,
        solver="auto",
        link_components=False,
        proximity=0.02,
        speck_fraction=0.01,
        coarsen=0,
        coarsen_above=0,
        coarsen_by="faces",
        refine_rounds=0,
        min_fragment_fraction=0.0,
        explore=1.0,
        one_hierarchy=False,
    ),
}

#: The package's default: the paper's framework with the ingredients that
#: earned their place on the tuning half of the benchmark (see docs/method.md,
#: "Presets" and benchmarks/results/ablation):
#: - concavity: dihedral factor exp(-20 theta / pi) on concave edges (parts
#:   meet at concave creases: the minima rule), on top of the shape-index rule;
#: - edge_length: weights times shared edge length, so a cut costs its length;
#: - split_order "cheeger": split the part whose best cut is cheapest, not the
#:   largest part;
#: - multi_sweep over 4 eigenvectors: small appendages show up in higher
#:   eigenvectors, the Fiedler vector only gives the most balanced cut;
#: - balance 0.7: a generalised ratio that penalises small sides less, with a
#:   floor of 0.5 % of the faces per side (min_fraction);
#: - forced cuts at balance 0.2: with a target count, a part without a natural
#:   boundary (best cut scoring above 0.17) loses a small piece instead of
#:   being halved;
#: - refine_rounds / min_fragment_fraction: boundary clean-up;
#: - coarsening to ~3000 aggregates above 5000 faces (fast, and the large-mesh path).
_PRESETS["default"] = dict(
    _PRESETS["paper"],
    # The surface-scale signals (curvature_scale, bend_scale, volume="area",
    # one_hierarchy) are options, not the default: measured on all 190
    # development models and their four re-triangulations they did not beat
    # the per-triangle default (docs/results.md "Parts that follow the shape").
    concavity=20.0,
    edge_length=True,
    split_order="cheeger",
    multi_sweep=True,
    n_vectors=4,
    balance=0.7,
    min_fraction=0.005,
    forced_balance=0.2,
    refine_rounds=2,
    min_fragment_fraction=0.01,
    # Automatic mode, chosen on the tuning half from the deep hierarchies of
    # benchmarks/auto_rules.py and checked on the real automatic path: stop at
    # the first cut (cheapest first) scoring above 0.2.
    max_score=0.2,
    stop_rule="first",
    # At most 12 parts in automatic mode: people made more on 9 % of the
    # development models (the benchmark's k), and noisy or coarse real meshes
    # otherwise shatter (the cow: 52 parts).
    max_segments=12,
    # Solve on ~3000 aggregates for every mesh above 5000 faces, then refine on
    # the full mesh: on the 190 development models this scores the same as the
    # direct solve within 0.001 (1-RI 0.102 vs 0.101, benchmarks/results/ablation)
    # at about half the time, and its cost no longer grows with the number of faces.
    coarsen=3000,
    coarsen_above=5000,
    # Real-world meshes: non-manifold fans, nearby components and specks are
    # linked (docs/real-meshes.md); no development model has any.
    link_components=True,
    explore=2.0,
    # The cut ranking (docs/method.md "Presets"): 24 fixed directions of the embedding
    # besides its eigenvectors, and cuts within 10 % of the cheapest tied in favour of
    # the larger smaller side. Chosen on the tuning half by the mean 1-RI over the
    # originals and their four re-triangulations (0.114 without them and with
    # near_tie alone, 0.112 with both); on all 190 models the mean goes from 0.112 to
    # 0.107, the originals from 0.102 to 0.101 and the locally refined copies from
    # 0.128 to 0.114 (benchmarks/results/retriangulation_default, _default_0.2).
    # Measured worse: the 22 unevenly meshed originals, 0.136 to 0.162.
    directions=24,
    near_tie=0.1,
)

#: CAD-like parts (planes and smooth patches meeting at sharp edges, e.g. the
#: fandisk): the default plus sharp feature lines as boundaries. An edge bent at
#: least 45 degrees and 3x more than the other, non-sharp edges of its faces, on
#: a line of such edges at least 2 average radii long, keeps 1 % of its
#: similarity. The line length keeps out the isolated bent edges of coarse
#: organic meshes (the cow's longest line is 0.8 radii, the fandisk's network
#: 35). Not the default: on the benchmark's mechanical parts people do not cut
#: along every feature line (docs/real-meshes.md).
#: It keeps the cut ranking of 0.2 (directions=0, near_tie=0): with the new ranking
#: the automatic mode cuts a 1 x 2 x 3 box meshed 9 x 9 per side into 8 parts
#: instead of its six sides (tests/test_segment.py).
_PRESETS["cad"] = dict(_PRESETS["default"], sharp_angle=45.0, sharp_weight=0.01, sharp_line=2.0,
                       directions=0, near_tie=0.0)

#: Every signal at a fixed surface scale (docs/results.md "Parts that follow the shape"):
#: curvature over 2 % of sqrt(area) from the dihedral angles, concave creases
#: also read over 0.6 %, parts weighed by area with equal-area aggregates, and
#: one hierarchy (-k K is level K of the automatic run). Measured on the 190
#: development models at the target k: the best mean over the originals and
#: their four re-triangulations (0.099, default 0.105), as good on the originals
#: (0.099 both) and far steadier where one region is refined (local copies: 11 %
#: of models change parts, default 29 %).
#: The band takes its 0.1 in full only on strongly curved saddles (band_curvedness,
#: curvedness x average radius from 0.5 to 1.5): the wrinkled inside of a cup and
#: a shallow dent are weak saddles and were cut into patches; people's boundaries
#: in the band are at 4-5. Chosen on the tuning half (automatic mode 0.120 -> 0.113;
#: ramps 0.25-1, 0.5-1, 0-1.5, 0.75-1.5, 0.5-2, 1-2, 1-3, 2-4: 0.116 to 0.124),
#: held-out 0.127 -> 0.121; at the target k the mean over the originals and their
#: copies goes 0.099 -> 0.096 (benchmarks/results/retriangulation_surface, _auto).
#: Five coarsenings and the medoid hierarchy (consensus=5): the aggregates follow the
#: triangles, so which of two near-tied cuts wins followed them too (the same mesh with
#: another tie-break of the matching changed parts by more than 0.10 on a fifth of the
#: models that move on a copy). On the 190 development models at the target k the mean over
#: the originals and their four copies goes 0.096 -> 0.095 (originals 0.095 both), models
#: changing parts on the half-refined copies 12 -> 8 %, on the locally refined ones 10 -> 7 %;
#: automatic 0.117 -> 0.116; 1.7x the benchmark's time (docs/results.md "Consensus").
#: The automatic count by significance (docs/results.md "The automatic count by
#: significance"): a split, forced ones too, is natural while score x crease^3 / share^1.6
#: <= 2.75 (share: the smaller side's part of the surface's area; crease: 1 through smooth
#: surface, near 0 along a concave crease). Small sides weigh against a cut and a crease
#: for it, so specks and the smooth pieces of thin parts (a table's leg cut again) stop
#: the count, while a fin behind a crease (a forced cut by the score) does not. Exponents
#: and threshold chosen together on the tuning half over the originals and their four
#: copies, on a grid whose optimum is a flat ridge (benchmarks/auto_rules.py); the same
#: rule for the default was no better than its score rule (the tuning half chose
#: exponents 0).
_PRESETS["surface"] = dict(_PRESETS["default"], curvature_scale=0.02, bend_scale=0.006,
                           volume="area", one_hierarchy=True, forced_score=0.2,
                           band_curvedness=(0.5, 1.5), consensus=5,
                           coarsen_by="area",  # (volume="area" implies it; stated here)
                           significance=(3.0, 1.6), max_significance=2.75)

#: Read-only: a preset's values never change at run time (``paper`` never
#: changes at all); pass options to override them.
PRESETS = MappingProxyType({name: MappingProxyType(values) for name, values in _PRESETS.items()})

DEFAULT_PRESET = "default"


def _number(lo=None, hi=None, lo_open=False, integer=False, optional=False, inf=False):
    """A checker: a real (or integer) number within the given bounds.

    ``optional`` also accepts None; ``inf`` also accepts +infinity.
    """
    def check(value):
        if value is None and optional:
            return None
        what = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"must be {what}" + (" or null" if optional else ""))
        x = float(value)
        if math.isnan(x) or math.isinf(x) and not (inf and x > 0):
            raise ValueError("must be finite")
        if integer:
            if not x.is_integer():
                raise ValueError(f"must be {what}")
            x = int(x)
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise ValueError(f"must be {'>' if lo_open else '>='} {lo}")
        if hi is not None and x > hi:
            raise ValueError(f"must be <= {hi}")
        return x
    return check


def _choice(*values):
    def check(value):
        if value not in values:
            raise ValueError("must be one of " + ", ".join(repr(v) for v in values))
        return value
    return check


def _flag(value):
    if not isinstance(value, bool):
        raise ValueError("must be true or false")
    return value


def _pair(value, what):
    """Two numbers (lo, hi) as floats, or ValueError saying ``what`` is expected."""
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"must be {what}") from None
    return lo, hi


def _ramp(value):
    if value is None:
        return None
    lo, hi = _pair(value, "a pair of numbers (lo, hi) or null")
    if not (0.0 <= lo < hi and math.isfinite(hi)):
        raise ValueError("must satisfy 0 <= lo < hi < inf")
    return (lo, hi)


def _exponents(value):
    if value is None:
        return None
    c, s = _pair(value, "a pair of exponents (c, s) or null")
    if not (0.0 <= c <= 10.0 and 0.0 <= s <= 10.0):
        raise ValueError("must satisfy 0 <= c, s <= 10")
    return (c, s)


def _band(value):
    lo, hi = _pair(value, "a pair of numbers (lo, hi)")
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError("must satisfy 0 <= lo < hi <= 1")
    return (lo, hi)


#: How each option's value is checked (and normalised) before use.
_CHECKS = {
    "curvature_scale": _number(0, 1),
    "bend_scale": _number(0, 1),
    "thickness": _number(0, 100),
    "thickness_scale": _number(0, 1, lo_open=True),
    "flat_threshold": _number(0),
    "band": _band,
    "band_rule": _choice("both", "either", "mean", "none"),
    "band_weight": _number(0, lo_open=True),
    "band_curvedness": _ramp,
    # Negative strengths weight edges up instead of down (measured in the tuning log).
    "concavity": _number(),
    "sharp_angle": _number(0, 180),
    "sharp_weight": _number(0, 1, lo_open=True),
    "sharp_line": _number(0, 1000),
    "edge_length": _flag,
    "volume": _choice("degree", "area"),
    "balance": _number(0, 1, lo_open=True),
    "n_vectors": _number(2, integer=True),
    "normalize_rows": _flag,
    "multi_sweep": _flag,
    "near_tie": _number(0, 1),
    "directions": _number(0, 256, integer=True),
    "consensus": _number(1, 64, integer=True),
    "split_order": _choice("faces", "area", "cheeger", "significance"),
    "min_fraction": _number(0, 0.5),
    "forced_score": _number(0, lo_open=True, inf=True),
    "forced_balance": _number(0, 1, lo_open=True, optional=True),
    "max_score": _number(0, lo_open=True, inf=True),
    "significance": _exponents,
    "max_significance": _number(0, lo_open=True, inf=True),
    "rank_exponents": _exponents,
    "stop_rule": _choice("first", "skip"),
    "max_segments": _number(1, integer=True),
    "solver": _choice("auto", "dense", "eigsh", "lobpcg"),
    "link_components": _flag,
    "proximity": _number(0),
    "speck_fraction": _number(0, 0.5),
    "coarsen": _number(0, integer=True),
    "coarsen_above": _number(0, integer=True),
    "coarsen_by": _choice("faces", "area"),
    "refine_rounds": _number(0, integer=True),
    "min_fragment_fraction": _number(0, 0.5),
    "explore": _number(1),
    "one_hierarchy": _flag,
}


def resolve_options(preset, options):
    """Preset values updated by explicit options, with unknown names and bad values rejected.

    Parameters
    ----------
    preset : str, a key of :data:`PRESETS`.
    options : dict of overrides.

    Returns
    -------
    dict, a fresh copy.
    """
    if preset not in PRESETS:
        raise ParameterError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    params = dict(PRESETS[preset])
    unknown = sorted(set(options) - set(params))
    if unknown:
        import difflib

        close = {u: difflib.get_close_matches(str(u), list(params), n=1) for u in unknown}
        hint = "; ".join(f"did you mean {c[0]} for {u}?" for u, c in close.items() if c)
        raise ParameterError(f"unknown option(s) {unknown}" + (f" ({hint})" if hint else "")
                             + f"; valid options: {sorted(params)}")
    for name, value in options.items():
        try:
            params[name] = _CHECKS[name](value)
        except ValueError as exc:
            raise ParameterError(f"option {name}={value!r} {exc} ({OPTION_DOCS[name]})") from None
    return params
