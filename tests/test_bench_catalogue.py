"""bench/bench_catalogue.py's generated catalogue: batches of the distributed bench's
corpus under distinct names, read back by the builder's pairs-file reader, the first
batch's solids the same as that bench's corpus of the same seed (no build or timing)."""

from __future__ import annotations

import numpy as np

from bench.bench_catalogue import make_catalogue
from bench.bench_distributed import corpus_items, make_corpus
from graspdb.build.catalogue import load_catalogue


def test_batches_are_named_apart_and_read_back(tmp_path):
    path, pairs = make_catalogue(tmp_path / "cat", batches=2, seed=3)
    cat = load_catalogue(path)
    names = [p.name for p in cat.parts]
    assert len(names) == 80 and len(set(names)) == 80
    assert len(cat.pairs) == len(pairs) == 40
    assert {n.split("_")[0] for n in names} == {"c000", "c001"}
    # every pair names two parts of its own batch
    for a, b, _ in pairs:
        assert a.split("_")[0] == b.split("_")[0] and a in names and b in names


def test_batches_differ_and_the_plain_corpus_is_unchanged(tmp_path):
    one, _ = corpus_items(np.random.default_rng([3, 0]), prefix="x_")
    two, _ = corpus_items(np.random.default_rng([3, 1]), prefix="x_")
    assert one.keys() == two.keys()
    assert any(one[k].volume() != two[k].volume() for k in one)
    # make_corpus (bench_distributed) still writes its 40 unprefixed parts and 20 pairs
    cat = load_catalogue(make_corpus(tmp_path / "plain", seed=0))
    assert len(cat.parts) == 40 and len(cat.pairs) == 20
    assert not any("_" in p.name for p in cat.parts)
