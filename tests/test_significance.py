"""The automatic mode's significance rule (options ``significance``, ``max_significance``).

A split is natural while ``score * crease**c * share**(-s)`` is at most
``max_significance``. The mechanism is tested here with exponents (2, 0.4) and 0.13,
where a thin smooth rod stays whole; the ``surface`` preset's own values (3, 1.6) and
2.75 were chosen on the benchmark (docs/results.md) and still cut that rod.
"""

import numpy as np
import pymeshlab
import pytest

from meshlab_spectral.core.recursive import significance_of
from meshlab_spectral.errors import ParameterError
from meshlab_spectral.meshlab.filter import segment_meshset
from meshlab_spectral.testing.synthetic import revolution_mesh, sphere_chain

RULE = {"significance": (2.0, 0.4), "max_significance": 0.13}


def _meshset(v, f):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f))
    return ms


def _rod(radius=0.15, length=8.0):
    """A capsule: a cylinder with hemispherical caps, smooth everywhere (no crease)."""
    half = length / 2 - radius

    def profile(z):
        return np.where(np.abs(z) < half, radius,
                        np.sqrt(np.maximum(radius ** 2 - (np.abs(z) - half) ** 2, 0.0)))

    return revolution_mesh(profile, -length / 2, length / 2, n_rings=160, n_around=24)


def test_significance_by_hand():
    # 0.2 * 0.5^2 * 0.25^-0.5 = 0.2 * 0.25 * 2
    assert significance_of(0.2, 0.5, 0.25, (2.0, 0.5)) == pytest.approx(0.1)
    # Exponents 0: the score itself.
    assert significance_of(0.17, 0.3, 0.01, (0.0, 0.0)) == pytest.approx(0.17)
    # An unknown crease (no lengths) reads as smooth surface (1).
    assert significance_of(0.2, float("nan"), 1.0, (3.0, 0.0)) == pytest.approx(0.2)
    # A smaller piece is less significant (a larger value) at the same score and crease.
    assert significance_of(0.1, 0.5, 0.02, (2, 0.4)) > significance_of(0.1, 0.5, 0.2, (2, 0.4))


def test_a_thin_smooth_rod_stays_whole_and_a_chain_of_balls_keeps_its_parts():
    # A capsule 27 times as long as it is thick has no part boundary, but cutting it
    # across is cheap: the score rule makes it 4 parts (cuts at crease 1, scores
    # 0.12-0.18 under the 0.2 threshold). The significance rule keeps it whole, and
    # still cuts three balls joined by saddle necks at the necks.
    v, f = _rod()
    by_score = segment_meshset(_meshset(v, f), None, "surface", significance=None)
    assert by_score.n_segments > 1
    assert all(s.crease > 0.99 for s in by_score.hierarchy.splits[:by_score.n_segments - 1])
    by_significance = segment_meshset(_meshset(v, f), None, "surface", **RULE)
    assert by_significance.n_segments == 1
    # The preset's own values, chosen on the benchmark, let balanced smooth cuts through
    # (their share is large): a known limit, said in docs/results.md.
    assert segment_meshset(_meshset(v, f), None, "surface").n_segments > 1

    v, f, neck_z = sphere_chain(3)
    seg = segment_meshset(_meshset(v, f), None, "surface", **RULE)
    assert seg.n_segments == 3
    centre_z = v[f].mean(axis=1)[:, 2]
    ball = np.digitize(centre_z, neck_z)
    for b in range(3):  # each ball is one part (up to the faces next to a neck)
        far = (ball == b) & (np.abs(centre_z[:, None] - neck_z[None]).min(axis=1) > 0.3)
        assert np.unique(seg.labels[far]).size == 1


@pytest.mark.parametrize("mesh", ["sample", "rod"])
def test_an_automatic_run_stops_at_the_first_split_above_the_threshold(sample_path, mesh):
    # One hierarchy: the automatic result is the deep run's level just before the
    # first split (natural or forced) whose significance, recomputed here from the
    # recorded score, crease and areas, is above the threshold (capped at 12 parts).
    # The rod's splits after its first are forced cuts: they count too.
    source = sample_path if mesh == "sample" else _meshset(*_rod(radius=0.3))
    options = {k: v for k, v in RULE.items() if k != "max_significance"}
    deep = segment_meshset(source, None, "surface", **options, max_significance=np.inf)
    total = deep.hierarchy.nodes[0].area
    values = [significance_of(s.score, s.crease, min(s.areas) / total, RULE["significance"])
              for s in deep.hierarchy.splits]
    kinds = [s.kind for s in deep.hierarchy.splits]
    assert len(values) >= 11 and min(values) < max(values)
    forced_kept = False
    for t in sorted({float(np.median(values)), float(np.min(values[:11])) * 1.01,
                     float(np.max(values[:11])) * 1.01, 0.13}):
        n = next((i for i, (kind, value) in enumerate(zip(kinds, values))
                  if kind != "component" and value > t), len(values))
        auto = segment_meshset(source, None, "surface", **options, max_significance=t)
        expected = min(n + 1, 12)
        assert auto.n_segments == expected, t
        assert np.array_equal(auto.labels, deep.labels_at(expected)), t
        forced_kept |= "forced" in kinds[:expected - 1]
    assert forced_kept or mesh != "rod"


@pytest.mark.parametrize("value", [(-1, 0.4), (2, 11), "strong", (1, 2, 3)])
def test_bad_exponents_are_refused_with_the_option_named(sample_path, value):
    with pytest.raises(ParameterError, match="significance"):
        segment_meshset(sample_path, None, significance=value)


def test_a_one_part_result_names_the_significance_it_failed():
    # The rod kept whole by the rule: the hint says the whole mesh's best cut's
    # significance (recomputed here by hand) and the threshold it is above, and which
    # option to raise.
    import re

    from meshlab_spectral.cli.outputs import one_part_hint

    v, f = _rod()
    seg = segment_meshset(_meshset(v, f), None, "surface", **RULE)
    assert seg.n_segments == 1
    root = seg.hierarchy.splits[0]
    c, s = RULE["significance"]
    share = min(root.areas) / sum(root.areas)
    expected = root.score * root.crease ** c / share ** s
    hint = one_part_hint(seg)
    said = re.search(r"significance ([0-9.e+-]+) .*above max_significance=([0-9.]*[0-9])", hint)
    assert said and "raise -o max_significance" in hint, hint
    assert float(said.group(1)) == pytest.approx(expected, rel=2e-3)
    assert expected > float(said.group(2)) == RULE["max_significance"]


def test_ranked_sweeps_follow_the_rank_not_the_ratio():
    # Three cliques, A (4 nodes) - B (12) - C (12), joined by one link each: A-B of
    # weight 0.005, B-C of weight 0.2. One column orders A, B, C: its best cut cuts A off
    # (0.005 / vol A = 0.005 / 12.005). The other orders C, A, B: A sits between C and B,
    # so its best cut cuts C off (0.2 / 132.2, higher). By ratio the A cut comes first; a
    # rank preferring the larger smaller side puts the C cut first.
    import scipy.sparse as sp

    from meshlab_spectral.core.bisection import _ranked_sweeps
    from meshlab_spectral.core.cheeger import sweep_graph

    sizes, blocks = (4, 12, 12), []
    start = np.cumsum((0,) + sizes)
    for a, b in zip(start[:-1], start[1:]):
        i, j = np.meshgrid(np.arange(a, b), np.arange(a, b))
        keep = i != j
        blocks.append((i[keep], j[keep], np.ones(keep.sum())))
    i = np.concatenate([b[0] for b in blocks] + [[3, 4, 15, 16]])
    j = np.concatenate([b[1] for b in blocks] + [[4, 3, 16, 15]])
    w = np.concatenate([b[2] for b in blocks] + [[0.005, 0.005, 0.2, 0.2]])
    adj = sp.csr_matrix((w, (i, j)), shape=(28, 28))
    graph = sweep_graph(adj, None)
    a_first = np.repeat([0.0, 1.0, 2.0], sizes) + np.arange(28) * 1e-3
    c_first = np.repeat([1.0, 2.0, 0.0], sizes) + np.arange(28) * 1e-3
    by_ratio = _ranked_sweeps(graph, [c_first, a_first], 1.0, 1, None, 0.0, 0.0)
    assert by_ratio[0][1] is a_first and by_ratio[0][0].mask.sum() == 4
    assert by_ratio[0][0].ratio == pytest.approx(0.005 / 12.005)
    assert by_ratio[1][0].ratio == pytest.approx(0.2 / 132.2)
    assert by_ratio[1][0].mask[16:].all() and not by_ratio[1][0].mask[:16].any()
    larger_side = _ranked_sweeps(graph, [a_first, c_first], 1.0, 1, None, 0.0, 0.0,
                                 rank=lambda s: -min(s.mask.sum(), (~s.mask).sum()))
    assert larger_side[0][1] is c_first and larger_side[1][1] is a_first


def test_ranking_by_significance_with_zero_exponents_is_ranking_by_ratio(sample_path):
    # rank_exponents (0, 0): ratio * crease^0 * share^0 is the ratio, between parts and
    # between a part's columns: the hierarchy of split_order="cheeger" without near-ties.
    plain = segment_meshset(sample_path, 8, "surface", near_tie=0.0)
    ranked = segment_meshset(sample_path, 8, "surface", near_tie=0.0,
                             split_order="significance", rank_exponents=(0.0, 0.0))
    assert np.array_equal(plain.labels, ranked.labels)
    # A strong preference for large sides changes which cuts come first.
    large = segment_meshset(sample_path, 8, "surface", split_order="significance",
                            rank_exponents=(0.0, 2.0))
    total = large.hierarchy.nodes[0].area
    first = [min(s.areas) / total for s in plain.hierarchy.splits[:3]]
    assert min(min(s.areas) / total for s in large.hierarchy.splits[:3]) > min(first)


def test_ranking_by_significance_needs_its_exponents(sample_path):
    with pytest.raises(ParameterError, match="rank_exponents"):
        segment_meshset(sample_path, 4, "surface", split_order="significance")
