"""One run at a time on an object-store data root: a lease, as pipeline.core.lock is on a disk.

A writer holds the object ``.lock``: made by a conditional PUT (``If-None-Match: *``: of two
runs, one makes it), holding who has it and until when (an expiry, epoch seconds). A thread of
the holder renews it every third of its term (``If-Match`` on the tag it last wrote), so it
stays live while the run goes on; a run killed with -9 stops renewing, and a run that finds the
lease expired takes it over (``If-Match`` on the tag it read: of two such runs, one wins).
Readers hold ``.lock.readers/<id>`` objects, renewed the same way: many at once, never beside a
writer (a writer takes ``.lock``, then waits until no reader lease is live; a reader makes its
lease, then gives it up and waits while a live ``.lock`` is there). Waiting prints the holder.

The term is $SITCOST_LEASE_SECONDS (default 30): a killed run's data root is free that long
after its last renewal.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import orjson

from pipeline.core.errors import DataLocked
from pipeline.core.store import Store

__all__ = ["LEASE_NAME", "READERS", "lease_seconds", "store_lock"]

LEASE_NAME = ".lock"
READERS = ".lock.readers/"
_POLL = 0.5


def lease_seconds() -> float:
    """The lease term in seconds ($SITCOST_LEASE_SECONDS, default 30; at least 1)."""
    try:
        return max(1.0, float(os.environ.get("SITCOST_LEASE_SECONDS", "30")))
    except ValueError:
        return 30.0


@dataclass(frozen=True)
class _Lease:
    holder: str
    expires: float
    token: str

    def doc(self) -> bytes:
        d = {"holder": self.holder, "expires": self.expires, "token": self.token}
        return orjson.dumps(d)


def _read(store: Store, name: str) -> tuple[_Lease, str] | None:
    """The lease object and its tag; None when there is none. An unreadable one counts as
    expired (a writer killed mid-PUT leaves none: a PUT is whole)."""
    st = store.stat(name)
    if st is None:
        return None
    try:
        d = orjson.loads(store.read_bytes(name))
        lease = _Lease(str(d["holder"]), float(d["expires"]), str(d["token"]))
    except FileNotFoundError:
        return None
    except (orjson.JSONDecodeError, KeyError, TypeError, ValueError):
        lease = _Lease("an unreadable lease", 0.0, "")
    return lease, st.tag


class _Held:
    """A lease this process holds, and the thread that renews it."""

    def __init__(self, store: Store, name: str, lease: _Lease, tag: str, term: float) -> None:
        self.store, self.name, self.lease, self.tag, self.term = store, name, lease, tag, term
        self.lost = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._renew, daemon=True, name="sitcost-lease")
        self._thread.start()

    def _renew(self) -> None:
        while not self._stop.wait(self.term / 3):
            new = _Lease(self.lease.holder, time.time() + self.term, self.lease.token)
            try:
                ok = self.store.replace(self.name, new.doc(), self.tag)
                st = self.store.stat(self.name) if ok else None
            except OSError:
                continue  # the store did not answer: try again; the term covers a few misses
            if st is None:
                self.lost = True
                print(f"sitcost: {self.store}: lost the lease {self.name}", file=sys.stderr)
                return
            self.lease, self.tag = new, st.tag

    def release(self) -> None:
        self._stop.set()
        self._thread.join()
        if not self.lost:
            cur = _read(self.store, self.name)
            if cur is not None and cur[0].token == self.lease.token:
                self.store.delete(self.name)


def _take(store: Store, name: str, lease: _Lease, term: float) -> tuple[_Held | None, _Lease]:
    """Make the lease object or take an expired one over: (held, None-holder) or (None, the
    live lease in the way)."""
    if store.create(name, lease.doc()):
        got = _read(store, name)
    else:
        cur = _read(store, name)
        if cur is None:
            return None, _Lease("another run (just gone)", time.time() + _POLL, "")
        if cur[0].expires > time.time():
            return None, cur[0]
        got = _read(store, name) if store.replace(name, lease.doc(), cur[1]) else None
    if got is None or got[0].token != lease.token:
        return None, got[0] if got is not None else lease
    return _Held(store, name, lease, got[1], term), lease


def _live_readers(store: Store) -> list[_Lease]:
    now = time.time()
    out = []
    for name in store.list(READERS):
        cur = _read(store, name)
        if cur is None:
            continue
        if cur[0].expires > now:
            out.append(cur[0])
        else:
            store.delete(name)  # a reader killed with -9: its lease is over
    return out


class _Waiter:
    """Prints the first wait and the end of it, as pipeline.core.lock does."""

    def __init__(self, store: Store, wait: bool) -> None:
        self.store, self.wait, self.t0 = store, wait, 0.0

    def blocked(self, holder: str) -> None:
        if not self.wait:
            raise DataLocked(f"{self.store}: in use by {holder}")
        if not self.t0:
            self.t0 = time.monotonic()
            print(
                f"sitcost: {self.store} is in use by {holder}; waiting for it to finish",
                file=sys.stderr,
                flush=True,
            )
        time.sleep(_POLL)

    def done(self) -> None:
        if self.t0:
            print(
                f"sitcost: {self.store} is free after {time.monotonic() - self.t0:.1f} s; going on",
                file=sys.stderr,
                flush=True,
            )


@contextmanager
def store_lock(store: Store, what: str, wait: bool = True, shared: bool = False) -> Iterator[None]:
    """Hold the store's lease for the block (``shared``: a reader's); as
    pipeline.core.lock.data_lock: waits for a holder, printing one line to stderr, or raises
    DataLocked when ``wait`` is off. Not re-entrant."""
    term = lease_seconds()
    token = uuid.uuid4().hex
    holder = f"{what} (pid {os.getpid()} on {socket.gethostname()})"
    waiter = _Waiter(store, wait)
    held: _Held | None = None
    if shared:
        name = f"{READERS}{token}"
        while held is None:
            writer = _read(store, LEASE_NAME)
            if writer is not None and writer[0].expires > time.time():
                waiter.blocked(writer[0].holder)
                continue
            held, _ = _take(store, name, _Lease(holder, time.time() + term, token), term)
            assert held is not None  # a name of its own: nobody else makes it
            writer = _read(store, LEASE_NAME)
            if writer is not None and writer[0].expires > time.time():
                held.release()  # a writer came first: it waits for no reader it saw
                held = None
                waiter.blocked(writer[0].holder)
    else:
        while held is None:
            held, other = _take(store, LEASE_NAME, _Lease(holder, time.time() + term, token), term)
            if held is None:
                waiter.blocked(other.holder)
        try:
            while readers := _live_readers(store):
                waiter.blocked(readers[0].holder)
        except BaseException:
            held.release()
            raise
    waiter.done()
    try:
        yield
    finally:
        held.release()
    if held.lost:  # another run took the root over meanwhile: this one's outputs are in doubt
        raise DataLocked(f"{store}: the lease ran out during the run (renewals failed); run again")
