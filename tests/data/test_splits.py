import numpy as np
import pytest

from adapt.data.splits import split_blocks
from adapt.errors import ConfigError


@pytest.mark.parametrize("n, fractions, window", [(300, (0.6, 0.2, 0.2), 3), (200, (0.6, 0.0, 0.4), 1), (57, (0.5, 0.25, 0.25), 5)])
def test_no_positive_pair_straddles_two_blocks(n, fractions, window):
    blocks = split_blocks(n, fractions, guard=window)
    label = np.full(n, -1)
    for b, name in enumerate(("train", "val", "test")):
        assert (label[blocks[name]] == -1).all(), "blocks overlap"
        label[blocks[name]] = b
    for i in range(n):
        for j in range(i + 1, min(n, i + window + 1)):
            if label[i] >= 0 and label[j] >= 0:
                assert label[i] == label[j], f"frames {i} and {j} within +-{window} in two blocks"
    assert all(np.all(np.diff(blocks[k]) == 1) for k in ("train", "val", "test") if len(blocks[k]) > 1)
    assert len(blocks["all"]) == n


def test_block_sizes_follow_fractions():
    blocks = split_blocks(100, (0.6, 0.2, 0.2), guard=2)
    assert blocks["train"].tolist() == list(range(60))
    assert blocks["val"].tolist() == list(range(62, 80))
    assert blocks["test"].tolist() == list(range(82, 100))


def test_bad_fractions():
    with pytest.raises(ConfigError, match="data.splits"):
        split_blocks(10, (0.5, 0.2, 0.2), guard=0)
