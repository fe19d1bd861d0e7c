"""The background consumer that overlaps encoding with rendering."""

import threading

import pytest

from avhead._pipeline import Background, in_background
from avhead.errors import ConfigError


def test_items_are_consumed_in_order_on_another_thread():
    seen, threads = [], set()

    def consume(item):
        seen.append(item)
        threads.add(threading.get_ident())

    with in_background(consume, depth=2) as put:
        for i in range(50):
            put(i)
    assert seen == list(range(50))
    assert threads and threading.get_ident() not in threads


def test_a_worker_error_reaches_the_caller():
    def consume(item):
        if item == 3:
            raise OSError(f"disk full at {item}")

    with pytest.raises(OSError, match="disk full at 3"), in_background(consume) as put:
        for i in range(5):
            put(i)  # the error comes at a later put or when the block ends


def test_a_caller_error_stops_the_worker_without_consuming_the_rest():
    seen = []
    gate = threading.Event()

    def consume(item):
        gate.wait(5)
        seen.append(item)

    with pytest.raises(KeyError), in_background(consume, depth=10) as put:
        for i in range(5):
            put(i)
        gate.set()
        raise KeyError("render failed")
    assert len(seen) <= 1  # at most the item in progress


def test_bad_depth():
    with pytest.raises(ConfigError, match="depth must be >= 1, got 0"):
        Background(print, depth=0)
