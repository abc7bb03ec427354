"""The tuning / held-out split of the PSB development half used to choose presets.

Within each category the models are sorted by id; the first five are the
*tuning* models (parameters were chosen on them only), the last five are
*held out*. No category or model is special-cased anywhere in the package.
"""

import csv

def split_pairs(pairs):
    """(tuning ids, held-out ids) of ``(id, category)`` pairs, as lists of str."""
    by_cat = {}
    for mid, cat in pairs:
        by_cat.setdefault(cat, []).append(int(mid))
    tune, hold = [], []
    for ids in by_cat.values():
        ids.sort()
        tune += [str(i) for i in ids[:5]]
        hold += [str(i) for i in ids[5:]]
    return tune, hold


def split_ids(table):
    """(tuning ids, held-out ids) of a segment-count table (the data's ``nseg*.tsv``,
    as :func:`meshlab_spectral.evaluation.benchmark.resolve_data` finds it)."""
    with open(table) as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    return split_pairs((r["id"], r["category"]) for r in rows)


if __name__ == "__main__":
    import sys

    t, h = split_ids(sys.argv[1])
    print("tune:", ",".join(t))
    print("holdout:", ",".join(h))
