import pytest

from avhead.corpus.split import SplitSpec, hash_unit, read_id_list
from avhead.errors import ConfigError, CorpusError

IDS = [f"utt{i:04d}" for i in range(1000)]


def test_hash_split_is_deterministic_and_order_free():
    spec = SplitSpec(test_fraction=0.2, seed=7)
    forward = {i: spec.assign(i) for i in IDS}
    backward = {i: SplitSpec(test_fraction=0.2, seed=7).assign(i) for i in reversed(IDS)}
    assert forward == backward
    share = sum(v == "test" for v in forward.values()) / len(IDS)
    assert 0.17 < share < 0.23


def test_seed_and_fraction_change_the_split():
    a = [SplitSpec(seed=0).assign(i) for i in IDS]
    b = [SplitSpec(seed=1).assign(i) for i in IDS]
    assert a != b
    # a larger fraction only adds test utterances: nested test sets
    small = {i for i in IDS if SplitSpec(test_fraction=0.1).assign(i) == "test"}
    large = {i for i in IDS if SplitSpec(test_fraction=0.3).assign(i) == "test"}
    assert small < large
    assert all(SplitSpec(test_fraction=0.0).assign(i) == "train" for i in IDS)


def test_hash_unit_range_and_known_value():
    values = [hash_unit(i, seed=0) for i in IDS]
    assert all(0.0 <= v < 1.0 for v in values)
    # sha256("0:bbaf2n") starts with these 8 bytes: a regression guard on the documented rule
    import hashlib

    expected = int.from_bytes(hashlib.sha256(b"0:bbaf2n").digest()[:8], "big") / 2**64
    assert hash_unit("bbaf2n", seed=0) == expected


def test_list_split_and_description(tmp_path):
    path = tmp_path / "test.txt"
    path.write_text("# held out\nutt0001\n\nutt0002  # the second\n")
    spec = SplitSpec(test_ids=read_id_list(path), test_list=str(path))
    assert spec.method == "list"
    assert [spec.assign(i) for i in ("utt0001", "utt0002", "utt0003")] == ["test", "test", "train"]
    assert spec.describe() == {
        "method": "list",
        "test_list": str(path),
        "test_ids": ["utt0001", "utt0002"],
    }
    spec.check_ids(IDS)
    with pytest.raises(CorpusError, match=r"test list in .*test\.txt names 1 clip\(s\).*: utt0002"):
        spec.check_ids(["utt0001", "utt0003"])


def test_bad_split_parameters(tmp_path):
    with pytest.raises(ConfigError, match=r"test_fraction must be in \[0, 1\), got 1\.5"):
        SplitSpec(test_fraction=1.5)
    with pytest.raises(ConfigError, match=r"test_fraction must be a number in \[0, 1\), got 'a'"):
        SplitSpec(test_fraction="a")
    with pytest.raises(ConfigError, match=r"split seed must be an integer, got 1\.5"):
        SplitSpec(seed=1.5)
    with pytest.raises(CorpusError, match=r"test list .*nope\.txt does not exist"):
        read_id_list(tmp_path / "nope.txt")
    (tmp_path / "two.txt").write_text("a b\n")
    with pytest.raises(CorpusError, match=r"two\.txt, line 1: expected one utterance id per line"):
        read_id_list(tmp_path / "two.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(CorpusError, match=r"test list .*empty\.txt names no utterance"):
        read_id_list(tmp_path / "empty.txt")
