"""The lease on an object-store root, between processes on the real test S3 server: one writer
at a time, readers together but never beside a writer, a dead holder's lease taken over."""

from __future__ import annotations

import subprocess
import sys
import time

import orjson
import pytest

from pipeline.core.errors import DataLocked
from pipeline.core.lease import LEASE_NAME, READERS, store_lock
from pipeline.core.paths import REPO
from pipeline.core.store import Store
from tests.s3server import environ_with

TRY = """
import sys
from pipeline.core.lease import store_lock
from pipeline.core.store import Store
with store_lock(
    Store(sys.argv[1]), "the other run", wait=sys.argv[2] == "wait", shared=sys.argv[3] == "shared"
):
    print("got it", flush=True)
"""


def _other(
    url: str, env: dict[str, str], wait: bool, shared: bool = False
) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", TRY, url, "wait" if wait else "stop", "shared" if shared else "x"],
        cwd=REPO,
        env=environ_with(env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_second_writer_stops_or_waits_and_says_for_whom(
    s3_root: str, s3_env: dict[str, str]
) -> None:
    store = Store(s3_root)
    with store_lock(store, "sitcost process"):
        assert "sitcost process (pid" in orjson.loads(store.read_bytes(LEASE_NAME))["holder"]
        out, err = _other(s3_root, s3_env, wait=False).communicate(timeout=60)
        assert out == "" and "DataLocked" in err and "in use by sitcost process (pid" in err
        waiter = _other(s3_root, s3_env, wait=True)
        time.sleep(2.0)
        assert waiter.poll() is None  # still waiting
    out, err = waiter.communicate(timeout=60)
    assert out == "got it\n" and "is in use by sitcost process" in err and "going on" in err
    assert not store.exists(LEASE_NAME)  # released


def test_the_lease_is_renewed_while_held(s3_root: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SITCOST_LEASE_SECONDS", "1.5")
    store = Store(s3_root)
    with store_lock(store, "long run"):
        first = orjson.loads(store.read_bytes(LEASE_NAME))["expires"]
        time.sleep(2.5)  # longer than the term: still held, renewed meanwhile
        now = orjson.loads(store.read_bytes(LEASE_NAME))
        assert now["expires"] > first and now["expires"] > time.time()
        with pytest.raises(DataLocked), store_lock(store, "second", wait=False):
            pass


def test_an_expired_lease_is_taken_over(s3_root: str, s3_env: dict[str, str]) -> None:
    store = Store(s3_root)
    dead = {"holder": "a run killed with -9", "expires": time.time() - 1, "token": "x"}
    store.write_bytes(LEASE_NAME, orjson.dumps(dead))
    store.write_bytes(f"{READERS}y", orjson.dumps({**dead, "token": "y"}))
    out, err = _other(s3_root, s3_env, wait=False).communicate(timeout=60)
    assert out == "got it\n", err
    assert store.list() == {}  # both dead leases gone, its own released
    store.write_bytes(LEASE_NAME, b"")  # what a local root's empty .lock file is, copied
    with store_lock(store, "after a copy", wait=False):
        assert "after a copy" in orjson.loads(store.read_bytes(LEASE_NAME))["holder"]


def test_readers_share_but_never_beside_a_writer(s3_root: str, s3_env: dict[str, str]) -> None:
    store = Store(s3_root)
    with store_lock(store, "sitcost sql", shared=True):
        out, _ = _other(s3_root, s3_env, wait=False, shared=True).communicate(timeout=60)
        assert out == "got it\n"  # another reader
        out, err = _other(s3_root, s3_env, wait=False).communicate(timeout=60)
        assert out == "" and "in use by sitcost sql (pid" in err  # a writer
        writer = _other(s3_root, s3_env, wait=True)
        time.sleep(2.0)
        assert writer.poll() is None
    out, err = writer.communicate(timeout=60)
    assert out == "got it\n" and "going on" in err
    with store_lock(store, "sitcost process"):
        out, err = _other(s3_root, s3_env, wait=False, shared=True).communicate(timeout=60)
        assert out == "" and "in use by sitcost process (pid" in err  # a reader waits
    assert store.list() == {}


def test_a_lease_taken_over_meanwhile_fails_the_run(
    s3_root: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("SITCOST_LEASE_SECONDS", "1.5")
    store = Store(s3_root)
    other = {"holder": "a run that found it expired", "expires": time.time() + 60, "token": "z"}
    lost = pytest.raises(DataLocked, match="the lease ran out during the run")
    with lost, store_lock(store, "slow run"):
        store.write_bytes(LEASE_NAME, orjson.dumps(other))  # as a takeover leaves it
        time.sleep(1.5)  # a renewal or two: refused (another tag)
    assert "lost the lease .lock" in capsys.readouterr().err
    assert orjson.loads(store.read_bytes(LEASE_NAME))["token"] == "z"  # not deleted: not ours
