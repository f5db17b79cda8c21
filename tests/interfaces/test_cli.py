"""The `sitcost` command: every command's options come with it, and only with it (start-up
loads no stage); bad arguments, a full disk and a corrupt lookup get one line and a non-zero
exit, never a traceback; times with an offset are the site's local time; long queries stop on
Ctrl-C or a timeout."""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import pytest

from pipeline.core.paths import REPO, SHARED_DATA, DataPaths
from pipeline.formats.catalog import dataset_world
from pipeline.interfaces import sql_check, sql_shell
from pipeline.interfaces.cli import build_parser, main
from pipeline.interfaces.sql_check import QueryFailed
from pipeline.model.settings import TrainingSettings
from pipeline.wiring.shells import Settings
from tests import lobby_events as le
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


def test_a_reader_that_leaves_the_pipe_gets_no_error(small_dataset: DataPaths) -> None:
    query = "select * from range(1000000)"
    cmd = [sys.executable, "-m", "pipeline.interfaces.cli", "--data", str(small_dataset.root)]
    with subprocess.Popen(
        [*cmd, "sql", query, "--max-rows", "1000000"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as proc:
        assert proc.stdout is not None and proc.stderr is not None
        assert proc.stdout.readline().strip() == "range"  # as `| head -1` reads it
        proc.stdout.close()
        err = proc.stderr.read()
        assert proc.wait(timeout=60) == 141 and err == ""


def test_ctrl_c_stops_a_long_query(small_dataset: DataPaths) -> None:
    con = sql_shell.open_readonly(small_dataset)
    (stmt,) = sql_check.statements(con, LONG)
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


# ------------------------------------------------------------------ the parser and start-up
def _commands(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> list[tuple[str, ...]]:
    """Every command and subcommand of ``parser`` (their options added, as when given)."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                add = sub.get_default("add_options")
                if add is not None:
                    sub.set_defaults(add_options=None)
                    add(sub)
                out += [(*prefix, name), *_commands(sub, (*prefix, name))]
    return out


COMMANDS = _commands(build_parser())


def test_the_commands_are_the_groups_commands() -> None:
    top = {c[0] for c in COMMANDS}
    assert {"process", "train", "costs", "plan", "nav2", "scene", "sql", "report"} <= top
    assert {("world", "import"), ("grid", "eval"), ("grid", "episode")} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_has_its_help(
    capsys: pytest.CaptureFixture[str], command: tuple[str, ...]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main([*command, "--help"])
    out = capsys.readouterr().out
    assert exit_.value.code == 0 and out.startswith(f"usage: sitcost {' '.join(command)}")


def test_option_defaults_are_the_settings_defaults() -> None:
    stage, training = Settings(), TrainingSettings()
    got = build_parser().parse_args(["process"])
    assert (got.threshold, got.blame) == (stage.threshold, stage.blame.value)
    got = build_parser().parse_args(["train"])
    assert (
        TrainingSettings(
            got.min_events, got.one_se, got.half_life_days, got.seed, got.folds, got.prior
        )
        == training
    )


def _modules_after(code: str) -> list[str]:
    """The heavy libraries a fresh interpreter holds after running ``code``."""
    probe = (
        f"{code}\nimport sys, json\n"
        "print(json.dumps(sorted(m for m in ('numba', 'sklearn', 'polars', 'scipy') "
        "if m in sys.modules)))"
    )
    got = subprocess.run(
        [sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, check=True
    )
    loaded: list[str] = json.loads(got.stdout.splitlines()[-1])
    return loaded


def test_the_cli_and_its_help_load_no_heavy_library() -> None:
    assert _modules_after("import pipeline.interfaces.cli") == []
    help_ = (
        "from pipeline.interfaces.cli import main\n"
        "import contextlib, io\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['--help'])"
    )
    assert _modules_after(help_) == []
    # a command loads what it runs, not what the other commands need
    sql = "from pipeline.interfaces.cli import build_parser\nbuild_parser().parse_args(['sql', 'select 1'])"
    assert not {"numba", "sklearn", "scipy"} & set(_modules_after(sql))


# ------------------------------------------------------------------ issue 28: hostile input
@pytest.fixture(scope="module")
def lobby(small_dataset: DataPaths, tmp_path_factory: pytest.TempPathFactory) -> DataPaths:
    """The six processed traces (their world, wean-lobby) and the lobby events, trained by
    `sitcost train`."""
    root = tmp_path_factory.mktemp("cli") / "lobby"
    shutil.copytree(small_dataset.root, root, ignore=shutil.ignore_patterns("raw"))
    dp = le.write_dataset(root)
    assert main(["--data", str(root), "train"]) == 0
    return dp


def _costs(capsys: pytest.CaptureFixture[str], dp: DataPaths, when: str) -> dict[str, object]:
    assert main(["--data", str(dp.root), "costs", "--when", when, "--json"]) == 0
    doc: dict[str, object] = json.loads(capsys.readouterr().out)
    return doc


def test_a_time_with_an_offset_is_the_sites_local_time(
    lobby: DataPaths, capsys: pytest.CaptureFixture[str]
) -> None:
    zone = ZoneInfo(dataset_world(lobby).timezone)
    local = datetime(2025, 3, 12, 12, 15)  # a Wednesday, in the lobby's lunch crowd
    instant = local.replace(tzinfo=zone)
    as_utc = instant.astimezone(ZoneInfo("UTC")).strftime("%Y-%m-%dT%H:%MZ")
    as_plus5 = instant.astimezone(ZoneInfo("Asia/Karachi")).isoformat(timespec="minutes")
    want = _costs(capsys, lobby, local.isoformat(timespec="minutes"))
    assert _costs(capsys, lobby, as_utc) == want
    assert _costs(capsys, lobby, as_plus5) == want
    # the same digits without the offset are another local time: the offset was not dropped
    assert _costs(capsys, lobby, as_utc.removesuffix("Z")) != want


def test_a_corrupt_lookup_is_one_line_and_train_writes_it_again(
    lobby: DataPaths, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "d"
    shutil.copytree(lobby.root, root)
    dp = DataPaths(root)
    good = dp.costs.read_bytes()
    for junk in (b"x,y\n", good[: len(good) // 2]):
        dp.costs.write_bytes(junk)
        for command in (
            ["sql", "select count(*) from events"],
            ["costs", "--when", "2025-03-12T12:15"],
            ["report", "--out", str(tmp_path / "report")],
        ):
            code, err = _run(capsys, "--data", str(root), *command)
            assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
            assert err.startswith(f"sitcost: {dp.costs}: not a readable Parquet cost lookup")
    assert main(["--data", str(root), "train"]) == 0
    assert "not a readable Parquet cost lookup" in capsys.readouterr().err
    assert dp.costs.read_bytes() == good  # the same training, the same lookup
    code, err = _run(capsys, "--data", str(root), "sql", "select count(*) from costs")
    assert code == 0 and err == ""


def test_sql_output_inside_the_data_root_is_refused(
    small_dataset: DataPaths, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "link"
    link.symlink_to(small_dataset.root.resolve())
    for out in (small_dataset.events / "x.csv", link / "models" / "costs.parquet", link):
        code, err = _run(
            capsys, "--data", str(small_dataset.root), "sql", "select 'x'", "--parquet", str(out)
        )
        assert code == 2 and err.count("\n") == 1, err
        assert (
            err
            == f"sitcost: {out}: inside the data root {small_dataset.root}; write the answer elsewhere\n"
        )
    assert not (small_dataset.events / "x.csv").exists()
    assert not small_dataset.costs.exists()
    code, _ = _run(
        capsys,
        "--data",
        str(small_dataset.root),
        "sql",
        "select 'x'",
        "--csv",
        str(tmp_path / "x.csv"),
    )
    assert code == 0 and (tmp_path / "x.csv").read_text() == '"\'x\'"\n"x"\n'


def test_a_world_name_must_be_a_safe_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = SHARED_DATA / "nav2" / "depot_graph.geojson"
    if not graph.exists():
        pytest.skip(f"{graph} not available")
    out = tmp_path / "w.yaml"
    for name in ("../../evil", "..", "a/b", "x" * 81):
        code, err = _run(capsys, "world", "import", str(graph), "--name", name, "--out", str(out))
        assert code == 2 and err.count("\n") == 1 and "is not a safe name" in err, err
    unsafe = tmp_path / "my site_graph.geojson"  # the default name is the file's stem
    shutil.copy(graph, unsafe)
    code, err = _run(capsys, "world", "import", str(unsafe), "--out", str(out))
    assert code == 2 and err.endswith("give --name\n") and "'my site'" in err, err
    assert not out.exists()
    code, _ = _run(capsys, "world", "import", str(unsafe), "--name", "my-site", "--out", str(out))
    assert code == 0 and "name: my-site" in out.read_text()


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("command", "credentials"),
    [
        (["process"], False),
        (["sql", "select 1"], True),
        (["root", "copy", "s3://bucket/root", "local"], True),
    ],
)
def test_an_unreachable_bucket_or_no_credentials_give_one_line(
    command: list[str], credentials: bool, tmp_path: Path
) -> None:
    """No credentials, or an endpoint on a closed port: one line naming the root and the
    client's fault, no traceback, no credential."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    env |= {
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{_closed_port()}",
        "AWS_EC2_METADATA_DISABLED": "true",
    }
    env |= {"AWS_DEFAULT_REGION": "us-east-1", "HOME": str(tmp_path)}  # no ~/.aws
    if credentials:
        env |= {"AWS_ACCESS_KEY_ID": "AKIDTESTKEY", "AWS_SECRET_ACCESS_KEY": "s3cr3t-value"}
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.interfaces.cli", "--data", "s3://bucket/root", *command],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and run.stderr.startswith("sitcost: s3://bucket/root: ")
    fault = "EndpointConnectionError" if credentials else "NoCredentialsError"
    assert fault in run.stderr
    assert "s3cr3t" not in run.stderr and "AKIDTESTKEY" not in run.stderr
