"""The `sitcost` command: bad arguments and a full disk get one line and a non-zero exit, never a
traceback; long queries stop on Ctrl-C or a timeout."""

from __future__ import annotations

import io
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pipeline.core.paths import REPO, DataPaths
from pipeline.interfaces import sql_shell
from pipeline.interfaces.cli import main
from pipeline.interfaces.sql_shell import QueryFailed
from tests.data import copy_raw

LONG = "select count(*) from range(100000000000) as a, range(10) as b"


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    """main(argv) in this process: (exit code, stderr)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["costs", "--when", "yesterday"], "'yesterday' is not an ISO 8601 local time"),
        (["costs", "--when", ""], "'' is not an ISO 8601 local time"),
        (["costs", "--when", "2024-13-45T99:99"], "month must be in 1..12"),
        (["plan", "O1", "O1", "--when", "2024-03-06T12:15"], "start and goal are both 'O1'"),
        (["process", "/nonexistent.mcap"], "/nonexistent.mcap: no such file"),
        (["sql", "--max-rows", "-5", "select 1"], "--max-rows: must be 0 or more, got -5"),
        (["sql", "--timeout", "0", "select 1"], "--timeout: must be a positive number"),
        (["process", "--jobs", "0"], "--jobs: must be 1 or more, got 0"),
        (["simulate", "--recipe", "default", "--jobs", "-2"], "--jobs: must be 1 or more"),
        (["process", "--threshold", "1.5"], "--threshold: must be in (0, 1], got 1.5"),
        (["process", "--threshold", "0"], "--threshold: must be in (0, 1], got 0"),
        (["process", "--threshold", "nan"], "--threshold: must be in (0, 1], got nan"),
        (["train", "--min-events", "0"], "--min-events: must be 1 or more, got 0"),
    ],
)
def test_bad_arguments_get_one_line(
    small_dataset: DataPaths, capsys: pytest.CaptureFixture[str], argv: list[str], says: str
) -> None:
    code, err = _run(capsys, "--data", str(small_dataset.root), *argv)
    assert code == 2 and says in err and err.count("\n") == 1, err
    assert "Traceback" not in err


@pytest.mark.parametrize("command", [["costs", "--when", "2024-03-06T12:15"], ["sql", "select 1"]])
def test_a_data_root_that_is_not_there_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]
) -> None:
    code, err = _run(capsys, "--data", str(tmp_path / "nosuch"), *command)
    assert (
        code == 2
        and err == f"sitcost: {tmp_path / 'nosuch'}: no such data root (--data, or $SITCOST_DATA)\n"
    )
    assert not (tmp_path / "nosuch").exists()


def test_an_unknown_node_is_named(
    small_dataset: DataPaths, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _run(
        capsys, "--data", str(small_dataset.root), "plan", "O1", "ZZ", "--when", "2024-03-06T12:15"
    )
    assert code == 2 and "has no node 'ZZ'" in err and err.count("\n") == 1


def _limited(nbytes: int) -> None:
    """In the child: files may not grow past ``nbytes`` (EFBIG, as a full disk gives ENOSPC)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))


def _sitcost(root: Path, *args: str, limit: int | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(root), *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=(lambda: _limited(limit)) if limit else None,
    )


def test_a_full_disk_is_one_line(small_dataset: DataPaths, small_raw: Path, tmp_path: Path) -> None:
    got = _sitcost(
        small_dataset.root, "sql", "select * from beliefs", "--csv", str(tmp_path / "b.csv"),
        limit=64 * 1024,
    )  # fmt: skip
    assert got.returncode == 1 and got.stderr.count("\n") == 1, got.stderr
    assert got.stderr.startswith("sitcost: ") and "File too large" in got.stderr
    root = copy_raw(small_raw, tmp_path / "d", 1).root
    got = _sitcost(root, "process", limit=4 * 1024)
    assert got.returncode == 1 and "Traceback" not in got.stderr
    last = got.stderr.splitlines()[-1]
    assert last.startswith("sitcost: ") and "File too large" in last
    # nothing was set aside as a bad file: a full disk is not the trace's fault
    assert not (root / "rejects").exists() or not list((root / "rejects").rglob("*.parquet"))


def test_ctrl_c_stops_a_long_query(small_dataset: DataPaths) -> None:
    con = sql_shell.open_readonly(small_dataset)
    (stmt,) = sql_shell.statements(con, LONG)
    # A shell in a terminal's foreground has Python's SIGINT handler; a test run started in the
    # background (CI, `make check &`) has SIGINT ignored, where the shell leaves it alone, so
    # the foreground's handler is put in place for this test.
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        # Ctrl-C as a terminal sends it, 1 s into the query (which would run for minutes)
        ctrl_c = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
        ctrl_c.start()
        t0 = time.perf_counter()
        with pytest.raises(QueryFailed, match=r"^interrupted$"):
            sql_shell.execute(con, stmt)
    finally:
        signal.signal(signal.SIGINT, old)
    assert time.perf_counter() - t0 < 30
    assert con.execute("select 42").fetchone() == (42,)  # the connection goes on
    con.close()


def test_the_shell_goes_on_after_a_timeout_and_a_bad_dot_command(
    small_dataset: DataPaths,
) -> None:
    con = sql_shell.open_readonly(small_dataset)
    out, err = io.StringIO(), io.StringIO()
    script = [".schema nosuch\n", f"{LONG};\n", "select 41 + 1 as answer;\n"]
    t0 = time.perf_counter()
    code = sql_shell.shell(con, script, out, err, timeout=0.5)
    assert time.perf_counter() - t0 < 20
    assert code == 1 and "answer\n------\n    42" in out.getvalue()
    assert "nosuch does not exist" in err.getvalue()
    assert "stopped: the query ran past --timeout 0.5 s" in err.getvalue()
    con.close()
