"""The slow cases of a parametrised test that wait on other processes (a notebook's kernel,
the C compiler), run two at a time.

pytest runs one test at a time; a case that spends its time in a child process leaves the
second core idle. :func:`run_selected` does the work of every case of one test selected
in this session at once, on a thread pool (the children run in parallel, the test
process waits), and returns each case's result for its test to check; called from a
module-scoped fixture, the first case pays for all and the others find their result.
Only the selected cases run (``-k``, ``-m`` and node ids are honoured).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import pytest

__all__ = ["WORKERS", "run_selected"]

#: cases at a time: two (the machines the suite is timed on have two cores), fewer on one
WORKERS = min(2, os.cpu_count() or 1)

K = TypeVar("K", bound=Hashable)
R = TypeVar("R")


def run_selected(request: pytest.FixtureRequest, test: str, case: Callable[[dict], K],
                 work: Callable[[K], R]) -> dict[K, R]:
    """``work(key)`` for every selected case of the test function named ``test``, where
    ``key = case(params)`` of the case's parameters, :data:`WORKERS` at a time: key ->
    result, in the order of the session's cases."""
    keys = list(dict.fromkeys(
        case(item.callspec.params) for item in request.session.items
        if getattr(item, "originalname", None) == test and hasattr(item, "callspec")))
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        return dict(zip(keys, pool.map(work, keys), strict=True))
