"""Deterministic train/test splits by utterance.

Every utterance id gets a number ``u = int(sha256(f"{seed}:{id}")[:8 bytes]) / 2**64`` in
[0, 1) that depends only on the id and the seed. Three methods, all independent of the order
in which utterances are processed (and so of the number of jobs and of resumed builds):

- ``"rank"`` (default): the ``round(test_fraction * n)`` ids with the smallest ``u`` among the
  ``n`` clips of the build are the test set: exactly the asked share (at least one test and one
  train utterance when ``n >= 2`` and the fraction is not 0). Adding clips may move an
  utterance near the boundary.
- ``"hash"``: an id is in the test set when ``u < test_fraction``: each utterance's split
  depends on its id alone, so adding clips never moves one, but the share is only *about* the
  fraction (binomial: 50 ± 6 of 250 clips at 0.2).
- ``"list"``: the ids named in a text file (one per line, ``#`` comments) are the test set.

>>> SplitSpec(test_fraction=0.5, seed=0).assign_all(["a", "b", "c", "d"])
{'a': 'test', 'b': 'train', 'c': 'train', 'd': 'test'}
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from avhead.errors import ConfigError, CorpusError

__all__ = ["SplitSpec", "SPLIT_METHODS", "hash_unit", "read_id_list", "TRAIN", "TEST"]

TRAIN, TEST = "train", "test"
#: Methods chosen by ``SplitSpec.method`` (a test list implies ``"list"``).
SPLIT_METHODS = ("rank", "hash")


def hash_unit(utt_id: str, *, seed: int) -> float:
    """A number in [0, 1) that depends only on ``utt_id`` and ``seed`` (SHA-256).

    Parameters
    ----------
    utt_id : str
        The utterance id.
    seed : int
        Seed of the hash.

    Returns
    -------
    float
        A number in [0, 1), uniform over ids.
    """
    digest = hashlib.sha256(f"{int(seed)}:{utt_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


@dataclass(frozen=True)
class SplitSpec:
    """How utterances are assigned to ``train`` and ``test``.

    Parameters
    ----------
    test_fraction : float
        Share of test utterances, in [0, 1) (exact with ``"rank"``, expected with ``"hash"``).
    seed : int
        Seed of the hash (another seed gives another, equally deterministic split).
    test_ids : frozenset of str, optional
        Explicit test set (the ``"list"`` method); ``test_fraction`` is then unused.
    test_list : str, optional
        Where ``test_ids`` came from (recorded in the manifest).
    rule : {"rank", "hash"}
        The method without a test list (see the module docstring).
    """

    test_fraction: float = 0.2
    seed: int = 0
    test_ids: frozenset[str] | None = None
    test_list: str | None = None
    rule: str = "rank"

    def __post_init__(self) -> None:
        f = self.test_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f):
            raise ConfigError(f"test_fraction must be a number in [0, 1), got {f!r}")
        if not 0.0 <= f < 1.0:
            raise ConfigError(f"test_fraction must be in [0, 1), got {f!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError(f"split seed must be an integer, got {self.seed!r}")
        if self.rule not in SPLIT_METHODS:
            raise ConfigError(f"split method must be one of {SPLIT_METHODS}, got {self.rule!r}")
        if self.test_ids is not None:
            object.__setattr__(self, "test_ids", frozenset(str(i) for i in self.test_ids))

    @property
    def method(self) -> str:
        return "list" if self.test_ids is not None else self.rule

    def assign_all(self, ids: Iterable[str]) -> dict[str, str]:
        """``{id: "train" | "test"}`` for every id (the rank method ranks them together)."""
        ids = sorted(set(ids))
        if self.test_ids is not None:
            return {i: TEST if i in self.test_ids else TRAIN for i in ids}
        units = {i: hash_unit(i, seed=self.seed) for i in ids}
        if self.rule == "hash":
            return {i: TEST if units[i] < self.test_fraction else TRAIN for i in ids}
        n_test = round(self.test_fraction * len(ids))
        if self.test_fraction > 0 and len(ids) >= 2:
            n_test = min(max(n_test, 1), len(ids) - 1)
        test = set(sorted(ids, key=lambda i: (units[i], i))[:n_test])
        return {i: TEST if i in test else TRAIN for i in ids}

    def describe(self) -> dict[str, Any]:
        """The method and its parameters, for the manifest's ``split`` field."""
        if self.test_ids is not None:
            return {
                "method": "list",
                "test_list": self.test_list,
                "test_ids": sorted(self.test_ids),
            }
        rule = {
            "rank": "the round(test_fraction * n) ids with the smallest u -> test",
            "hash": "u < test_fraction -> test",
        }[self.rule]
        return {
            "method": self.rule,
            "rule": f"u = sha256(f'{{seed}}:{{id}}'), first 8 bytes / 2**64; {rule}",
            "seed": self.seed,
            "test_fraction": self.test_fraction,
        }

    def check_ids(self, known: Iterable[str]) -> None:
        """With a test list: every listed id must be one of ``known`` (catches typos)."""
        if self.test_ids is None:
            return
        unknown = sorted(self.test_ids - set(known))
        if unknown:
            where = f" in {self.test_list}" if self.test_list else ""
            raise CorpusError(
                f"test list{where} names {len(unknown)} clip(s) that are not among the inputs: "
                f"{', '.join(unknown[:5])}{' ...' if len(unknown) > 5 else ''}"
            )


def read_id_list(path: str | Path) -> frozenset[str]:
    """Utterance ids from a text file: one per line; blank lines and ``#`` comments ignored.

    Parameters
    ----------
    path : str or Path
        The text file (UTF-8).

    Returns
    -------
    frozenset of str
        The ids.

    Raises
    ------
    CorpusError
        If the file cannot be read, a line holds more than one id, or it names no id.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CorpusError(f"test list {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CorpusError(f"cannot read test list {path}: {exc}") from exc
    ids = set()
    for lineno, line in enumerate(text.splitlines(), start=1):
        item = line.split("#", 1)[0].strip()
        if not item:
            continue
        if len(item.split()) != 1:
            raise CorpusError(
                f"{path}, line {lineno}: expected one utterance id per line, found {item!r}"
            )
        ids.add(item)
    if not ids:
        raise CorpusError(f"test list {path} names no utterance")
    return frozenset(ids)
