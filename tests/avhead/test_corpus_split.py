import pytest

from avhead.corpus.split import SplitSpec, hash_unit, read_id_list
from avhead.errors import ConfigError, CorpusError

IDS = [f"utt{i:04d}" for i in range(1000)]


def _tests(assignment: dict) -> set:
    return {i for i, v in assignment.items() if v == "test"}


@pytest.mark.parametrize("rule", ["rank", "hash"])
def test_split_is_deterministic_and_order_free(rule):
    spec = SplitSpec(test_fraction=0.2, seed=7, rule=rule)
    forward = spec.assign_all(IDS)
    backward = SplitSpec(test_fraction=0.2, seed=7, rule=rule).assign_all(reversed(IDS))
    assert forward == backward and set(forward) == set(IDS)
    share = len(_tests(forward)) / len(IDS)
    assert 0.17 < share < 0.23


def test_rank_gives_the_exact_share():
    for n in (2, 5, 37, 250):
        ids = IDS[:n]
        n_test = len(_tests(SplitSpec(test_fraction=0.2, seed=3).assign_all(ids)))
        assert n_test == min(max(round(0.2 * n), 1), n - 1)
    assert _tests(SplitSpec(test_fraction=0.0).assign_all(IDS)) == set()
    assert _tests(SplitSpec().assign_all(["only"])) == set()


def test_hash_split_depends_on_the_id_alone():
    spec = SplitSpec(test_fraction=0.2, seed=7, rule="hash")
    assert spec.assign_all(IDS[:10]) == {i: spec.assign_all(IDS)[i] for i in IDS[:10]}


@pytest.mark.parametrize("rule", ["rank", "hash"])
def test_seed_and_fraction_change_the_split(rule):
    assert SplitSpec(seed=0, rule=rule).assign_all(IDS) != SplitSpec(seed=1, rule=rule).assign_all(
        IDS
    )
    # a larger fraction only adds test utterances: nested test sets
    small = _tests(SplitSpec(test_fraction=0.1, rule=rule).assign_all(IDS))
    large = _tests(SplitSpec(test_fraction=0.3, rule=rule).assign_all(IDS))
    assert small < large
    # the rank rule takes the ids with the smallest hash units
    if rule == "rank":
        units = sorted(IDS, key=lambda i: hash_unit(i, seed=0))
        assert small == set(units[:100])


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
    assert spec.assign_all(["utt0001", "utt0002", "utt0003"]) == {
        "utt0001": "test",
        "utt0002": "test",
        "utt0003": "train",
    }
    assert spec.describe() == {
        "method": "list",
        "test_list": str(path),
        "test_ids": ["utt0001", "utt0002"],
    }
    spec.check_ids(IDS)
    with pytest.raises(CorpusError, match=r"test list in .*test\.txt names 1 clip\(s\).*: utt0002"):
        spec.check_ids(["utt0001", "utt0003"])


def test_bad_split_parameters(tmp_path):
    with pytest.raises(ConfigError, match=r"test_fraction must be a number in \[0, 1\), got 1\.5"):
        SplitSpec(test_fraction=1.5)
    with pytest.raises(ConfigError, match=r"test_fraction must be a number in \[0, 1\), got 'a'"):
        SplitSpec(test_fraction="a")
    with pytest.raises(ConfigError, match=r"split seed must be an integer, got 1\.5"):
        SplitSpec(seed=1.5)
    with pytest.raises(ConfigError, match=r"split method must be one of rank, hash, got 'random'"):
        SplitSpec(rule="random")
    with pytest.raises(CorpusError, match=r"test list .*nope\.txt does not exist"):
        read_id_list(tmp_path / "nope.txt")
    (tmp_path / "two.txt").write_text("a b\n")
    with pytest.raises(CorpusError, match=r"two\.txt, line 1: expected one utterance id per line"):
        read_id_list(tmp_path / "two.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(CorpusError, match=r"test list .*empty\.txt names no utterance"):
        read_id_list(tmp_path / "empty.txt")
