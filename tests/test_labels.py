import numpy as np
import pytest

from d2m2n.errors import D2M2NError
from d2m2n.maps.labels import load_labels, make_labels, map_hashes, save_labels
from d2m2n.world.expert import expert_labels


def test_labels_split_by_map_and_match_the_expert(tmp_path):
    train, test = make_labels("complex", 12, 20_000, seed=4)
    assert train.states + test.states >= 20_000
    assert 3.5 < train.states / test.states < 7  # about 5:1
    assert not set(map_hashes(train.grids)) & set(map_hashes(test.grids))
    assert len(set(map_hashes(train.grids))) == len(train.grids)  # deduplicated
    lab = expert_labels(train.grids[train.map_index[:50]], train.goals[:50])
    np.testing.assert_array_equal(lab.dist, train.dist[:50])
    np.testing.assert_array_equal(lab.optimal, train.optimal[:50])
    save_labels(tmp_path / "train.npz", train)
    back = load_labels(tmp_path / "train.npz")
    np.testing.assert_array_equal(back.optimal, train.optimal)
    assert back.meta["split"] == "train" and back.optimal.dtype == np.uint8


def test_labels_are_deterministic():
    a, _ = make_labels("simple", 12, 5_000, seed=9)
    b, _ = make_labels("simple", 12, 5_000, seed=9)
    np.testing.assert_array_equal(a.grids, b.grids)
    np.testing.assert_array_equal(a.optimal, b.optimal)


def test_bad_label_requests(tmp_path):
    with pytest.raises(D2M2NError):
        make_labels("complex", 12, 0)
    with pytest.raises(D2M2NError):
        load_labels(tmp_path / "missing.npz")


def test_concat_labels_keeps_maps_and_pairs_aligned():
    from d2m2n.maps.labels import concat_labels

    a, _ = make_labels("complex", 12, 3_000, seed=1)
    b, _ = make_labels("simple", 12, 3_000, seed=2)
    c = concat_labels(a, b)
    assert len(c) == len(a) + len(b) and len(c.grids) == len(a.grids) + len(b.grids)
    lab = expert_labels(c.grids[c.map_index[-5:]], c.goals[-5:])
    np.testing.assert_array_equal(lab.optimal, c.optimal[-5:])
