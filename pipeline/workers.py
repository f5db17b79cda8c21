"""One way to spread independent work over local processes, used by every stage that does.

Workers come from a fork server (not a plain fork): polars and numba keep thread pools, and a
process forked while they run can deadlock. The server preloads the package once, so each worker
starts warm.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

_PRELOAD = ["pipeline.run", "pipeline.evaluate"]


def parallel_map(fn: Callable[[T], R], items: Iterable[T], jobs: int) -> Iterator[R]:
    """fn over items in order, in ``jobs`` processes (in this process when jobs <= 1)."""
    work = list(items)
    if jobs <= 1 or len(work) <= 1:
        yield from map(fn, work)
        return
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        yield from pool.map(fn, work, chunksize=1)
