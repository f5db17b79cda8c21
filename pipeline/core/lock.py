"""One run at a time per data root: an exclusive lock on ``<root>/.lock`` (flock), held for a
whole command that writes the per-trace tables or the models; commands that only read them
(eval, learning) hold it shared, so they run beside each other but never beside a writer.

Two runs on one root would otherwise interleave: one run's ingest removes the partitions that the
other is reading, and the reader records a rejection. The second run waits (saying for whom) and
then finds everything up to date. The lock is released by the kernel when its holder exits, also
on kill -9, so a stale lock file is harmless. The file holds who has it, for the waiting message.
"""

from __future__ import annotations

import fcntl
import os
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pipeline.core.errors import DataLocked

LOCK_NAME = ".lock"


@contextmanager
def data_lock(root: Path, what: str, wait: bool = True, shared: bool = False) -> Iterator[None]:
    """Hold ``root``'s lock for the block; ``what`` says what this run does (for others' message).
    ``shared``: a reader's lock (many readers at once, no writer beside them).

    Waits for a holder, printing one line to stderr, or raises DataLocked when ``wait`` is off.
    Not re-entrant: take it once per command (a process that holds it and asks again waits for
    itself)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    try:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(path)
            if not wait:
                raise DataLocked(f"{root}: in use by {holder}") from None
            print(
                f"sitcost: {root} is in use by {holder}; waiting for it to finish",
                file=sys.stderr,
                flush=True,
            )
            t0 = time.monotonic()
            fcntl.flock(fd, mode)
            print(
                f"sitcost: {root} is free after {time.monotonic() - t0:.1f} s; going on",
                file=sys.stderr,
                flush=True,
            )
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{what} (pid {os.getpid()} on {socket.gethostname()})\n".encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)  # nobody holds it: the same data leaves the same files
    finally:
        os.close(fd)  # releases the lock


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text or "another run"
