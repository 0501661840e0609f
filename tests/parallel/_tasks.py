"""Module-level shard functions for the tests (workers import them by name)."""

from __future__ import annotations

import time

import numpy as np


def noisy_stats(item, *, scale=1.0):
    """A seeded, float-heavy result: the serial and parallel bytes must agree."""
    seed, n = item
    x = np.random.default_rng(seed).normal(size=(n, 4)) * scale
    return {"mean": x.mean(axis=0), "cov": np.cov(x.T), "n": np.int64(n)}


def slow_square(item, *, delay=0.0):
    time.sleep(delay)
    return np.arange(item, dtype=np.float64) ** 2


def as_record(item):
    return {"key": item, "pair": (item, item * 0.1), "nan": float("nan") if item == 3 else item}


def explode(item, **_):
    raise AssertionError(f"shard {item!r} was computed again")


def fail_on_two(item):
    if item == 2:
        raise ValueError("two is not allowed")
    return np.array([item])


def as_list(item):
    return [item, None]


def squares(items, *, delay=0.0, fail_on=None):
    """A batch function: one result per item, in order, yielded as each is done."""
    for item in items:
        time.sleep(delay)
        if item == fail_on:
            raise ValueError(f"{item} is not allowed")
        yield np.arange(item, dtype=np.float64) ** 2


def explode_batch(items, **_):
    raise AssertionError(f"shards {items!r} were computed again")


def too_few(items):
    yield from [np.zeros(1)] * (len(items) - 1)


def squares_logged(items, *, log):
    """:func:`squares`, noting each input it is given in the file ``log``."""
    with open(log, "a") as fh:
        fh.write(" ".join(map(str, items)) + "\n")
    yield from squares(items)
