"""Keyboard keys and header texts of the response grid, shared by the Qt app and the web site
(pure functions: no Qt, so that the site generator can use them without PySide6)."""

from __future__ import annotations

import string
from collections.abc import Sequence

__all__ = ["assign_keys", "common_affix"]

_KEY_POOL = string.ascii_lowercase + string.digits


def assign_keys(names: Sequence[str]) -> dict[str, str]:
    """One distinct key per name: its first unused letter or digit, else any unused one.

    Parameters
    ----------
    names : sequence of str
        Response labels, or the rows or columns of a grid, in display order.

    Returns
    -------
    dict of str to str
        Name -> key (lower-case letter or digit); names beyond the 36 keys get none (they are
        answered with the mouse).
    """
    keys: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        key = next((ch for ch in name.lower() if ch in _KEY_POOL and ch not in used), None)
        if key is None:
            key = next((ch for ch in _KEY_POOL if ch not in used), None)
        if key is None:
            continue  # more than 36 alternatives: the rest are mouse-only
        keys[name] = key
        used.add(key)
    return keys


def common_affix(texts: Sequence[str], *, suffix: bool) -> str:
    """The longest common prefix (or suffix) of the button texts of one row (or column).

    Parameters
    ----------
    texts : sequence of str
        The texts.
    suffix : bool
        The common suffix instead of the prefix.

    Returns
    -------
    str
        The common part; empty when there is none (or no text).
    """
    if not texts:
        return ""
    if suffix:
        return common_affix([t[::-1] for t in texts], suffix=False)[::-1]
    first = texts[0]
    n = 0
    while n < len(first) and all(len(t) > n and t[n] == first[n] for t in texts):
        n += 1
    return first[:n]
