"""The data root's lock: one holder at a time, the others wait (or stop) and say for whom."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.core.errors import DataLocked
from pipeline.core.lock import LOCK_NAME, data_lock
from pipeline.core.paths import REPO

TRY = """
import sys
from pathlib import Path
from pipeline.core.lock import data_lock
with data_lock(
    Path(sys.argv[1]), "the other run", wait=sys.argv[2] == "wait", shared=sys.argv[3] == "shared"
):
    print("got it", flush=True)
"""


def _other(root: Path, wait: bool, shared: bool = False) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            TRY,
            str(root),
            "wait" if wait else "stop",
            "shared" if shared else "x",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_second_holder_stops_or_waits_and_says_for_whom(tmp_path: Path) -> None:
    root = tmp_path / "d"
    with data_lock(root, "sitcost process"):
        assert "sitcost process (pid" in (root / LOCK_NAME).read_text()
        out, err = _other(root, wait=False).communicate(timeout=60)
        assert out == "" and "DataLocked" in err and "in use by sitcost process (pid" in err
        waiter = _other(root, wait=True)
        time.sleep(1.0)
        assert waiter.poll() is None  # still waiting
    out, err = waiter.communicate(timeout=60)
    assert out == "got it\n" and "is in use by sitcost process" in err and "going on" in err
    assert (root / LOCK_NAME).read_text() == ""  # released: nobody named


def test_the_lock_is_released_on_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), data_lock(tmp_path, "first"):
        raise RuntimeError("boom")
    with data_lock(tmp_path, "second", wait=False):
        pass
    # not re-entrant: a second hold in one process is refused, not a deadlock
    with (
        pytest.raises(DataLocked, match="in use by third"),
        data_lock(tmp_path, "third"),
        data_lock(tmp_path, "fourth", wait=False),
    ):
        pass


def test_readers_share_the_lock_and_a_writer_waits_for_them(tmp_path: Path) -> None:
    root = tmp_path / "d"
    with data_lock(root, "sitcost learning", shared=True):
        out, err = _other(root, wait=False).communicate(timeout=60)
        assert out == "" and "in use by sitcost learning (pid" in err  # a writer is kept out
        out, _ = _other(root, wait=False, shared=True).communicate(timeout=60)
        assert out == "got it\n"  # another reader (eval) beside it
        writer = _other(root, wait=True)
        time.sleep(1.0)
        assert writer.poll() is None
    out, err = writer.communicate(timeout=60)
    assert out == "got it\n" and "going on" in err
    with data_lock(root, "sitcost process"):  # and a reader waits for a writer
        out, err = _other(root, wait=False, shared=True).communicate(timeout=60)
        assert out == "" and "in use by sitcost process (pid" in err
