"""The consensus over coarsenings (numpy/scipy only): the hierarchy is built on several
coarsenings of the same graph (other tie-breaks of the matching, the finer rounds shared)
and the one whose first levels the others agree with most is kept, so which of two
near-tied cuts wins does not follow one coarsening's noise (option ``consensus``;
docs/results.md "Consensus over coarsenings")."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .chunks import index_dtype
from .coarsen import Coarsening, coarsen_graph

__all__ = ["coarsenings", "consensus_choice", "area_rand_error", "medoid"]


def coarsenings(base, volume, area, target, equal_area, runs):
    """``runs`` coarsenings of ``base`` to ``target`` aggregates: the plain one (salt 0,
    what one run gives) and ``runs - 1`` with other tie-breaks of the matching. The
    rounds down to 8 x ``target`` nodes are shared (they are most of the time, and the
    last rounds decide where the aggregate boundaries fall).

    Returns the coarsenings (each ``groups`` maps ``base``'s nodes) and, with
    ``runs > 1``, the shared rounds' result: each coarsening's aggregate of a shared
    node, (runs, n_shared), and the shared nodes' areas, for comparing the
    coarsenings on the shared nodes instead of every base node (the medoid); else None.
    """
    if runs == 1:
        return [coarsen_graph(base, volume, area, target, equal_area=equal_area)], None
    total = float(np.asarray(area, np.float64).sum())
    shared = coarsen_graph(base, volume, area, target, equal_area=equal_area, stop=8 * target)
    n_shared = shared.adjacency.shape[0]
    # Go on from the shared nodes themselves: each run's map of them is its own groups,
    # and composed with the shared map it is exactly what one call makes (g[groups]).
    start = Coarsening(groups=np.arange(n_shared, dtype=index_dtype(n_shared)),
                       adjacency=shared.adjacency, volume=shared.volume, area=shared.area)
    runs_on_shared = [coarsen_graph(None, None, None, target, equal_area=equal_area,
                                    salt=salt, start=start, total_area=total)
                      for salt in range(runs)]
    coarsenings = [Coarsening(groups=c.groups[shared.groups], adjacency=c.adjacency,
                              volume=c.volume, area=c.area) for c in runs_on_shared]
    return coarsenings, ([c.groups for c in runs_on_shared], shared.area)


def consensus_choice(coarsenings, on_shared, on):
    """The coarsening whose hierarchy the others agree with most (:func:`medoid`), from
    every coarsening's first 8 levels, whatever the count asked (the choice must not
    depend on it: -k K stays level K of the automatic run). ``on_shared``: the second
    value of :func:`coarsenings`; ``on(coarsening, count, probe)``: its hierarchy."""
    def probe(c):
        try:
            return on(c, _CONSENSUS_LEVELS, probe=True)
        except ParameterError:  # fewer parts possible: what the automatic run makes
            return on(c, None, probe=True)

    # Compared on the shared rounds' nodes (24k at most, not every face): the
    # coarsenings differ only above them.
    shared_maps, shared_area = on_shared
    return coarsenings[medoid([probe(c) for c in coarsenings], shared_maps, shared_area)]


def area_rand_error(a, b, weight):
    """The probability that two points drawn by ``weight`` (area) are in one part in one
    labelling and in two in the other: the Rand index's error, area-weighted (so it does
    not depend on how the surface is triangulated; the benchmark's unweighted pair count
    is :func:`~meshlab_spectral.evaluation.metrics.rand_index_error`). ``a``, ``b``: (n,)
    labels 0..k-1."""
    w = np.asarray(weight, np.float64)
    w = w / float(w.sum())
    kb = int(b.max()) + 1
    joint = np.bincount(a.astype(np.int64) * kb + b, weights=w)
    rows, cols = np.bincount(a, weights=w), np.bincount(b, weights=w)
    return float(max((rows ** 2).sum() + (cols ** 2).sum() - 2 * (joint ** 2).sum(), 0.0))


#: The levels the consensus compares (2..8: where the first, largest parts are decided).
_CONSENSUS_LEVELS = 8


def medoid(hierarchies, maps, area, deepest=_CONSENSUS_LEVELS):
    """Index of the hierarchy that agrees most with the others: the least sum of
    :func:`area_rand_error` over levels 2..``deepest`` (those both have; ties: the first).
    ``maps[i]``: each base node's node in hierarchy i."""
    n = len(hierarchies)
    depth = [min(h.max_segments, deepest) for h in hierarchies]
    pair_cost = np.zeros((n, n))
    for k in range(2, max(depth) + 1):
        # Each hierarchy's level k on the base nodes once (n_base values each), for all pairs.
        have = [i for i in range(n) if depth[i] >= k]
        labels = {i: hierarchies[i].labels(k)[maps[i]] for i in have}
        for x, i in enumerate(have):
            for j in have[x + 1:]:
                pair_cost[i, j] += area_rand_error(labels[i], labels[j], area)
        del labels
    cost = pair_cost.sum(axis=1) + pair_cost.sum(axis=0)
    # Equal costs (identical hierarchies) may differ in the last bits by the order of
    # their sums: such ties go to the first coarsening (the plain one when it is tied).
    return int(np.flatnonzero(cost <= cost.min() * (1 + 1e-12))[0])
