"""`sitcost sql`: real queries over the small default dataset answer; writes and reads outside
the data folders are refused, by the statement check and by DuckDB's own locks."""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import duckdb
import polars as pl
import pyarrow.parquet as pq
import pytest

from pipeline.core.errors import QueryRefused
from pipeline.core.paths import REPO, DataPaths
from pipeline.interfaces import sql_check, sql_shell


@pytest.fixture(scope="module")
def con(small_dataset: DataPaths) -> Iterator[duckdb.DuckDBPyConnection]:
    c = sql_shell.open_readonly(small_dataset)
    yield c
    c.close()


def sitcost_sql(
    dp: DataPaths, *args: str, stdin: str | None = None
) -> subprocess.CompletedProcess[str]:
    """The command as a user runs it."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.interfaces.cli",
            "--data",
            str(dp.root),
            "sql",
            *args,
        ],
        input=stdin,
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
        check=False,
    )


def test_a_real_query_answers(small_dataset: DataPaths) -> None:
    got = sitcost_sql(
        small_dataset,
        "select count(distinct trace) as traces, "
        "count(*) filter (where kind = 'traversal') as traversals from events",
    )
    assert got.returncode == 0, got.stderr
    header, _rule, values, count = got.stdout.splitlines()
    assert header.split() == ["traces", "|", "traversals"]
    traces, traversals = (int(v) for v in values.split("|"))
    truth = pl.scan_parquet(small_dataset.events / "trace=*" / "part-0.parquet").collect()
    assert traces == 6 and traversals == (truth["kind"] == "traversal").sum() > 0
    assert count == "(1 row)"


def test_views_cover_every_table_and_data_folders_are_readable(
    con: duckdb.DuckDBPyConnection, small_dataset: DataPaths
) -> None:
    out = io.StringIO()
    sql_shell.run_sql(con, "show tables;", out)
    for view in ("steps", "beliefs", "viterbi", "events", "costs", "rejects", "traces"):
        assert f"\n{view}" in out.getvalue()
    glob = str((small_dataset.root / "steps" / "*" / "part-0.parquet").resolve())
    r = sql_shell.execute(
        con, sql_check.statements(con, f"select count(*) from read_parquet('{glob}')")[0]
    )
    steps = pl.scan_parquet(small_dataset.steps / "trace=*" / "part-0.parquet").collect().height
    assert r.rows == [(steps,)]


def test_arcs_table_maps_events_to_corridors(con: duckdb.DuckDBPyConnection) -> None:
    (stmt,) = sql_check.statements(
        con,
        """
        select a.corridor, count(*) as traversals
        from events as e
        inner join arcs as a on e.arc = a.arc
        inner join traces as t on e.trace = t.trace and a.world_hash = t.world_hash
        where e.kind = 'traversal'
        group by a.corridor order by a.corridor""",
    )
    got = dict(sql_shell.execute(con, stmt).rows)
    (total,) = sql_shell.execute(
        con, sql_check.statements(con, "select count(*) from events where kind = 'traversal'")[0]
    ).rows[0]
    assert set(got) <= {"A", "B", "N", "P", "lobby"} and sum(got.values()) == total


@pytest.mark.parametrize(
    ("sql", "why"),
    [
        ("insert into events select * from events", "INSERT writes rows"),
        ("create table t as select 1", "CREATE creates an object"),
        ("copy (select * from events) to '/tmp/sitcost-events.csv'", "COPY reads or writes files"),
        ("attach '/tmp/sitcost.db' as other", "ATTACH opens a database file"),
        ("set enable_external_access = true", "SET changes a setting"),
        ("select 1; drop view events", "DROP drops an object"),
        ("explain analyze delete from events", "EXPLAIN of an DELETE statement"),
        ("install httpfs", "LOAD loads or installs an extension"),
    ],
)
def test_writes_and_settings_are_refused_by_the_check(
    con: duckdb.DuckDBPyConnection, sql: str, why: str
) -> None:
    with pytest.raises(QueryRefused, match=f"refused: {why}; this shell is read-only"):
        sql_check.statements(con, sql)


@pytest.mark.parametrize(
    "sql",
    [
        "select * from read_csv('/etc/passwd')",
        "select * from read_text('/etc/hostname')",
        "select * from read_parquet('/tmp/elsewhere/*.parquet')",
    ],
)
def test_reads_outside_the_data_folders_are_refused_by_duckdb(
    con: duckdb.DuckDBPyConnection, sql: str
) -> None:
    (stmt,) = sql_check.statements(con, sql)  # a SELECT: the check lets it through ...
    with pytest.raises(QueryRefused, match="disabled by configuration: only the dataset's"):
        sql_shell.execute(con, stmt)  # ... and DuckDB refuses the file


def test_the_configuration_is_locked(con: duckdb.DuckDBPyConnection) -> None:
    # even past the statement check, DuckDB itself refuses to turn external access back on
    with pytest.raises(duckdb.Error, match="locked"):
        con.execute("set enable_external_access = true")


def test_refusals_are_one_line_with_exit_code_2(small_dataset: DataPaths) -> None:
    for sql in ("insert into events select * from events", "select * from read_csv('/etc/passwd')"):
        got = sitcost_sql(small_dataset, sql)
        assert got.returncode == 2 and got.stdout == ""
        assert got.stderr.startswith("sitcost: refused: ") and got.stderr.count("\n") == 1


def test_csv_and_parquet_output(small_dataset: DataPaths, tmp_path: Path) -> None:
    sql = "select arc, count(*) as n from events group by arc order by arc"
    for fmt in ("csv", "parquet"):
        out = tmp_path / f"arcs.{fmt}"
        got = sitcost_sql(small_dataset, sql, f"--{fmt}", str(out))
        assert got.returncode == 0, got.stderr
        df = pl.read_csv(out) if fmt == "csv" else pl.from_arrow(pq.read_table(out))
        assert isinstance(df, pl.DataFrame) and df.columns == ["arc", "n"] and df.height > 5
        assert f"wrote {df.height} rows" in got.stderr
    listed = sitcost_sql(small_dataset, "select * from steps", "--csv", str(tmp_path / "s.csv"))
    assert listed.returncode == 2 and listed.stderr.count("\n") == 1
    assert "CSV cannot hold" in listed.stderr and not (tmp_path / "s.csv").exists()


def test_shell_reads_statements_from_stdin_and_goes_on_after_a_refusal(
    small_dataset: DataPaths,
) -> None:
    script = (
        "select count(*) as n\n  from traces;\n"
        "delete from events;\n"
        ".schema events\n"
        "select 41 + 1 as answer;\n"
    )
    got = sitcost_sql(small_dataset, stdin=script)
    assert got.returncode == 1  # something was refused
    assert "refused: DELETE writes rows" in got.stderr
    assert "n\n-\n6\n(1 row)" in got.stdout and "answer\n------\n    42" in got.stdout
    assert "support_share" in got.stdout  # .schema events


def test_table_is_cut_at_max_rows(con: duckdb.DuckDBPyConnection) -> None:
    (stmt,) = sql_check.statements(con, "select * from steps")
    text = sql_shell.format_table(sql_shell.execute(con, stmt, max_rows=3))
    assert text.count("\n") == 5 and "more not shown" in text


@pytest.mark.parametrize(
    ("sql", "why"),
    [
        ("with t as (delete from arcs returning *) select * from t", "DELETE inside a query"),
        ("with t as (insert into arcs select * from arcs returning *) select 1", "INSERT inside"),
        ("with t as (update arcs set arc = 0 returning *) select count(*) from t", "UPDATE inside"),
        ("select * from (with t as (delete from arcs returning arc) select arc from t)", "DELETE"),
        ("explain with t as (delete from arcs returning *) select * from t", "DELETE inside"),
    ],
)
def test_writes_nested_in_a_select_are_refused(
    con: duckdb.DuckDBPyConnection, sql: str, why: str
) -> None:
    before = con.execute("select count(*) from arcs").fetchone()
    with pytest.raises(QueryRefused, match=f"refused: {why}"):
        sql_check.statements(con, sql)
    assert con.execute("select count(*) from arcs").fetchone() == before


@pytest.mark.parametrize(
    "sql",
    [
        "with recursive r(n) as (select 1 union all select n + 1 from r where n < 3) select * from r",
        "with t as materialized (select arc from arcs) select count(*) from t",
        "select 1 union all select 2",
        "summarize arcs",
    ],
)
def test_reads_with_ctes_and_set_operations_still_run(
    con: duckdb.DuckDBPyConnection, sql: str
) -> None:
    (stmt,) = sql_check.statements(con, sql)
    assert sql_shell.execute(con, stmt).rows


def test_a_malformed_world_file_does_not_stop_sql(small_dataset: DataPaths, tmp_path: Path) -> None:
    # a data root as older code could leave it: a bad attachment stored under a claimed hash
    dp = DataPaths(tmp_path / "d")
    shutil.copytree(small_dataset.root, dp.root, ignore=shutil.ignore_patterns("raw"))
    (dp.worlds / "0123456789abcdef.yaml").write_text("name: [unclosed\n  nodes: {\n")
    got = sitcost_sql(dp, "select count(distinct world_hash) as n from arcs")
    assert got.returncode == 0, got.stderr
    assert "n\n-\n1\n" in got.stdout


# ------------------------------------------------------------------ issue 27: an s3:// root
def test_sql_on_a_bucket_answers_the_rows_of_the_local_root(
    small_dataset: DataPaths, s3_env: dict[str, str], s3_root: str, tmp_path: Path
) -> None:
    from pipeline.core.store import Store
    from pipeline.interfaces.commands.root import copy_root
    from tests.s3server import environ_with

    list(copy_root(small_dataset.root, Store(s3_root)))
    queries = [
        "select arc, count(*) as n, avg(weight) as w, min(entry_utc) as first from events "
        "group by arc order by arc",
        "select * from steps where trace = 'default-0003' order by step",
        "select corridor, count(*) from arcs group by corridor order by corridor",
    ]
    for sql in queries:
        here = sitcost_sql(small_dataset, sql, "--parquet", str(tmp_path / "here.parquet"))
        cmd = [sys.executable, "-m", "pipeline.interfaces.cli", "--data", s3_root, "sql", sql]
        there = subprocess.run(
            [*cmd, "--parquet", str(tmp_path / "there.parquet")],
            capture_output=True,
            text=True,
            cwd=REPO,
            env=environ_with(s3_env),
            timeout=120,
            check=False,
        )
        assert here.returncode == there.returncode == 0, there.stderr
        want, got = (pq.read_table(tmp_path / f"{w}.parquet") for w in ("here", "there"))
        assert want.num_rows > 0 and got.equals(want)
    con = sql_shell.open_readonly(Store(s3_root))
    for outside in ("raw/*.mcap", "manifests/ingest/*.json", "../other/steps/x.parquet"):
        (stmt,) = sql_check.statements(con, f"select * from read_text('{s3_root}/{outside}')")
        with pytest.raises(QueryRefused, match="only the dataset's"):
            sql_shell.execute(con, stmt)
    con.close()
