"""Deterministic train/test splits by utterance.

Two methods, both independent of the order in which utterances are processed:

- ``"hash"`` (default): utterance ``id`` goes to ``test`` when
  ``u = int(sha256(f"{seed}:{id}")[:8 bytes]) / 2**64 < test_fraction``. Each utterance's split
  depends only on its id and the seed, so re-running a build, resuming it, or adding clips never
  moves an existing utterance; the test share is *about* ``test_fraction`` (binomial: 50 ± 6 of
  250 clips at 0.2).
- ``"list"``: the ids named in a text file (one per line, ``#`` comments) are the test set.

>>> spec = SplitSpec(test_fraction=0.2, seed=0)
>>> spec.assign("bbaf2n") in ("train", "test")
True
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from avhead.errors import ConfigError, CorpusError

__all__ = ["SplitSpec", "hash_unit", "read_id_list", "TRAIN", "TEST"]

TRAIN, TEST = "train", "test"


def hash_unit(utt_id: str, *, seed: int) -> float:
    """A number in [0, 1) that depends only on ``utt_id`` and ``seed`` (SHA-256)."""
    digest = hashlib.sha256(f"{int(seed)}:{utt_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


@dataclass(frozen=True)
class SplitSpec:
    """How utterances are assigned to ``train`` and ``test``.

    Parameters
    ----------
    test_fraction : float
        Expected share of test utterances with the hash method, in [0, 1).
    seed : int
        Seed of the hash (another seed gives another, equally deterministic split).
    test_ids : frozenset of str, optional
        Explicit test set (the ``"list"`` method); ``test_fraction`` is then unused.
    test_list : str, optional
        Where ``test_ids`` came from (recorded in the manifest).
    """

    test_fraction: float = 0.2
    seed: int = 0
    test_ids: frozenset[str] | None = None
    test_list: str | None = None

    def __post_init__(self) -> None:
        f = self.test_fraction
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f):
            raise ConfigError(f"test_fraction must be a number in [0, 1), got {f!r}")
        if not 0.0 <= f < 1.0:
            raise ConfigError(f"test_fraction must be in [0, 1), got {f!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError(f"split seed must be an integer, got {self.seed!r}")
        if self.test_ids is not None:
            object.__setattr__(self, "test_ids", frozenset(str(i) for i in self.test_ids))

    @property
    def method(self) -> str:
        return "list" if self.test_ids is not None else "hash"

    def assign(self, utt_id: str) -> str:
        """``"train"`` or ``"test"`` for one utterance."""
        if self.test_ids is not None:
            return TEST if utt_id in self.test_ids else TRAIN
        return TEST if hash_unit(utt_id, seed=self.seed) < self.test_fraction else TRAIN

    def describe(self) -> dict[str, Any]:
        """The method and its parameters, for the manifest's ``split`` field."""
        if self.test_ids is not None:
            return {
                "method": "list",
                "test_list": self.test_list,
                "test_ids": sorted(self.test_ids),
            }
        return {
            "method": "hash",
            "hash": "sha256(f'{seed}:{id}'), first 8 bytes / 2**64 < test_fraction -> test",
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
    """Utterance ids from a text file: one per line; blank lines and ``#`` comments ignored."""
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
