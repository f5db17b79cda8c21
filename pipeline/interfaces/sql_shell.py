"""Ad hoc, read-only DuckDB SQL over a dataset's Parquet folders (``sitcost sql``).

The connection is pipeline.formats.db.connect's in-memory DuckDB with one view per table
(traces, steps, beliefs, truth, viterbi, events, recoveries, rejects, costs), plus a table
``arcs`` of the dataset's world files (which corridor an arc is in). Two locks keep it read-only:

- every statement is checked before it runs (pipeline.interfaces.sql_check: only queries);
- after the views exist, ``allowed_directories`` is set to the dataset's table folders,
  ``enable_external_access`` is turned off and ``lock_configuration`` on, so DuckDB itself
  refuses read_csv('/etc/passwd'), COPY, ATTACH, INSTALL/LOAD and any SET that would undo it.

Results print as an aligned text table (the first ``max_rows``), or go whole to a CSV or Parquet
file outside the data root, written by this process (DuckDB may not write files).
"""

from __future__ import annotations

import os
import select
import signal
import threading
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import duckdb

from pipeline.core.atomic import replacing
from pipeline.core.errors import QueryRefused, SitcostError, UsageError, WorldSpecError
from pipeline.core.paths import DataPaths
from pipeline.core.store import Store
from pipeline.formats import db
from pipeline.interfaces.sql_check import ALLOWED, QueryFailed, one_line, statements
from pipeline.model.world import parse_world

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "HELP",
    "MAX_ROWS",
    "Result",
    "execute",
    "export_sql",
    "format_table",
    "open_readonly",
    "output_file",
    "run_sql",
    "shell",
    "tty_lines",
]

MAX_ROWS = 40


# ------------------------------------------------------------------------------ the connection
def _table_folders(dp: db.Root) -> list[str]:
    """The folders the shell may read (each ending in a separator): every table's staging
    folder, the compacted layer that db.connect's views read, and the models folder."""
    names = [*db.PARTITIONED, "compact", "models"]
    if isinstance(dp, Store):
        return [dp.url_of(n) + "/" for n in names]
    return [str(dp.root / n) + os.sep for n in names]


# the arcs table's columns and DuckDB types; length is a float: an imported site's arcs are not
# whole metres
_ARCS = {
    "world": "varchar",
    "world_hash": "varchar",
    "arc": "integer",
    "from_node": "varchar",
    "to_node": "varchar",
    "type": "varchar",
    "corridor": "varchar",
    "length_m": "double",
}


def _world_texts(dp: db.Root) -> Iterator[tuple[str, str, str]]:
    """(hash, origin, text) of every world spec stored in the dataset, by name; a file that is
    not UTF-8 text is left out."""
    if isinstance(dp, Store):
        for name in dp.list("worlds"):
            stem = name.removeprefix("worlds/").removesuffix(".yaml")
            if name.endswith(".yaml") and "/" not in stem:
                with suppress(OSError, UnicodeDecodeError):
                    yield stem, dp.url_of(name), dp.read_bytes(name).decode()
        return
    for spec in sorted(dp.worlds.glob("*.yaml")) if dp.worlds.is_dir() else []:
        with suppress(OSError, UnicodeDecodeError):
            yield spec.stem, str(spec), spec.read_text()


def _arcs_columns(dp: db.Root) -> dict[str, list[Any]]:
    """The arcs of every world attached to the dataset's traces, column by column: world,
    arc, ends, type, corridor, length (m); what events.arc means on the map."""
    cols: dict[str, list[Any]] = {c: [] for c in _ARCS}
    for stem, origin, text in _world_texts(dp):
        try:
            w = parse_world(text, origin)
        except WorldSpecError:
            continue  # a grid map, or a file no trace can use: never a reason to refuse SQL
        for a in sorted(w.arcs.values(), key=lambda a: a.id):
            row = (w.name, stem, a.id, a.u, a.v, a.type, a.corridor, a.length)
            for c, v in zip(cols.values(), row, strict=True):
                c.append(v)
    return cols


def _create_arcs(con: duckdb.DuckDBPyConnection, dp: db.Root) -> None:
    """The table ``arcs`` (_ARCS) of the dataset's worlds."""
    con.execute(f"create table arcs ({', '.join(f'{c} {t}' for c, t in _ARCS.items())})")
    cols = _arcs_columns(dp)
    if cols["arc"]:
        values = ", ".join(f"unnest(${c}::{t}[])" for c, t in _ARCS.items())
        con.execute(f"insert into arcs select {values}", cols)


def open_readonly(dp: db.Root) -> duckdb.DuckDBPyConnection:
    """db.connect's views over ``dp`` and an ``arcs`` table of its worlds, then external access
    off and the configuration locked (on a Store root: the views' ``s3://`` folders only).

    Paths are made absolute first so that allowed_directories matches what the views read.
    """
    root = dp if isinstance(dp, Store) else DataPaths(dp.root.resolve())
    con = db.connect(root)
    _create_arcs(con, root)
    con.execute("set allowed_directories = $dirs", {"dirs": _table_folders(root)})
    con.execute("set enable_external_access = false")
    con.execute("set lock_configuration = true")
    return con


@dataclass(frozen=True)
class Result:
    """One statement's answer: column names, the rows fetched, and whether more were left."""

    columns: tuple[str, ...]
    rows: list[tuple[Any, ...]]
    more: bool


@contextmanager
def _on_ctrl_c(con: duckdb.DuckDBPyConnection) -> Iterator[threading.Event]:
    """While the block runs, Ctrl-C interrupts DuckDB and sets the event it yields.

    A Python signal handler runs only when the main thread is back in Python, which it is not
    during a long query: the signal's wakeup fd is written by the C handler at once, and a
    watcher thread calls DuckDB's interrupt. Off the main thread, or with SIGINT ignored (a
    background job), nothing changes."""
    hit = threading.Event()
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    ):
        yield hit
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            ready, _, _ = select.select([r], [], [], 0.1)
            if ready and os.read(r, 64) and not done.is_set():
                hit.set()
            # again every 0.1 s until the block ends: an interrupt that lands before DuckDB
            # has started the query is lost
            if hit.is_set() and not done.is_set():
                con.interrupt()

    old_handler = signal.signal(signal.SIGINT, lambda *_: hit.set())
    old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        yield hit
    finally:
        done.set()
        signal.set_wakeup_fd(old_fd)
        signal.signal(signal.SIGINT, old_handler)
        with suppress(BlockingIOError):
            os.write(w, b"\0")  # wakes the watcher now, not at its next 0.1 s poll
        watcher.join()
        os.close(r)
        os.close(w)


@contextmanager
def _stoppable(con: duckdb.DuckDBPyConnection, timeout: float | None) -> Iterator[None]:
    """Run a query that stops on Ctrl-C or after ``timeout`` seconds (a timer calls DuckDB's
    interrupt); either way QueryFailed, one line, and the connection stays usable."""
    done = threading.Event()

    def expire() -> None:
        # past the deadline, interrupt every 0.1 s until the query ends (one interrupt that
        # lands before DuckDB starts the query would be lost)
        if timeout is not None and not done.wait(timeout):
            while not done.wait(0.1):
                con.interrupt()

    timer = threading.Thread(target=expire, daemon=True) if timeout else None
    if timer is not None:
        timer.start()
    try:
        with _on_ctrl_c(con) as ctrl_c:
            try:
                yield
            except (duckdb.InterruptException, KeyboardInterrupt) as exc:
                if ctrl_c.is_set() or isinstance(exc, KeyboardInterrupt):
                    raise QueryFailed("interrupted") from exc
                raise QueryFailed(f"stopped: the query ran past --timeout {timeout:g} s") from exc
            if ctrl_c.is_set():
                raise QueryFailed("interrupted")
    finally:
        done.set()
        if timer is not None:
            timer.join()


def execute(
    con: duckdb.DuckDBPyConnection,
    stmt: Any,
    max_rows: int = MAX_ROWS,
    timeout: float | None = None,
) -> Result:
    """Run one checked statement; refusals by DuckDB's own locks become QueryRefused."""
    try:
        with _stoppable(con, timeout):
            res = con.execute(stmt)
            cols = tuple(d[0] for d in res.description or ())
            rows = res.fetchmany(max_rows + 1) if cols else []
    except duckdb.PermissionException as exc:
        raise QueryRefused(
            f"refused: {one_line(exc)}: only the dataset's table folders can be read"
        ) from exc
    except duckdb.Error as exc:
        if "configuration has been locked" in str(exc):
            raise QueryRefused(f"refused: {one_line(exc)}") from exc
        raise QueryFailed(one_line(exc)) from exc
    return Result(cols, rows[:max_rows], len(rows) > max_rows)


def _arrow_result(
    con: duckdb.DuckDBPyConnection, stmt: Any, timeout: float | None = None
) -> pa.Table:
    """The whole answer of one checked statement as an Arrow table."""
    try:
        with _stoppable(con, timeout):
            table: pa.Table = con.sql(stmt.query).to_arrow_table()
    except duckdb.PermissionException as exc:
        raise QueryRefused(f"refused: {one_line(exc)}") from exc
    except duckdb.Error as exc:
        raise QueryFailed(one_line(exc)) from exc
    return table


# ------------------------------------------------------------------------------ output
def _cell(v: Any) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, float):
        return f"{v + 0.0:.6g}"  # + 0.0 turns -0.0 into 0.0
    return str(v)


def format_table(result: Result) -> str:
    """An aligned text table with a row count line (numbers right-aligned)."""
    if not result.columns:
        return "ok"
    cells = [[_cell(v) for v in r] for r in result.rows]
    numeric = [
        all(
            isinstance(r[i], int | float) and not isinstance(r[i], bool)
            for r in result.rows
            if r[i] is not None
        )
        for i in range(len(result.columns))
    ]
    widths = [max([len(c), *(len(r[i]) for r in cells)]) for i, c in enumerate(result.columns)]

    def line(vals: Sequence[str]) -> str:
        return " | ".join(
            v.rjust(w) if numeric[i] else v.ljust(w)
            for i, (v, w) in enumerate(zip(vals, widths, strict=True))
        ).rstrip()

    out = [line(result.columns), "-+-".join("-" * w for w in widths)]
    out += [line(r) for r in cells]
    n = len(result.rows)
    out.append(
        f"({n} rows shown; more not shown: use --csv or --parquet for all)"
        if result.more
        else f"({n} row{'s' if n != 1 else ''})"
    )
    return "\n".join(out)


def output_file(file: Path, dp: db.Root) -> Path:
    """``file`` as an answer's destination; UsageError when it is inside the data root (an
    answer written over a table or the lookup would break every later reader; a local file is
    never inside an object-store root)."""
    if isinstance(dp, Store):
        return file
    target = file.resolve()
    root = dp.root.resolve()
    inside = target == root or root in target.parents
    if not inside and dp.root.exists():  # the same folder by another path (a bind mount)
        inside = any(a.exists() and os.path.samefile(a, root) for a in target.parents)
    if inside:
        raise UsageError(f"{file}: inside the data root {dp.root}; write the answer elsewhere")
    return file


def _write_result(table: pa.Table, out: Path, fmt: str) -> None:
    """Write an answer as CSV or Parquet (zstd), atomically."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    if fmt == "csv":
        nested = [f.name for f in table.schema if pa.types.is_nested(f.type)]
        if nested:  # CSV has no lists or structs; a Parquet answer keeps them
            raise QueryFailed(
                f"--csv: column {nested[0]} is a {table.schema.field(nested[0]).type}, which "
                "CSV cannot hold: select it as text (col::varchar) or use --parquet"
            )
    with replacing(out) as tmp:
        if fmt == "csv":
            pacsv.write_csv(table, tmp)
        else:
            pq.write_table(table, tmp, compression="zstd")


def run_sql(
    con: duckdb.DuckDBPyConnection,
    sql: str,
    out: TextIO,
    max_rows: int = MAX_ROWS,
    timeout: float | None = None,
) -> int:
    """Check every statement of ``sql``, then run them in order, printing each answer;
    ``timeout`` (s) stops each statement that runs longer."""
    stmts = statements(con, sql)
    for stmt in stmts:
        print(format_table(execute(con, stmt, max_rows, timeout)), file=out)
    return len(stmts)


def export_sql(
    con: duckdb.DuckDBPyConnection, sql: str, file: Path, fmt: str, timeout: float | None = None
) -> int:
    """Run one query and write its whole answer to ``file``; returns the rows written."""
    stmts = statements(con, sql)
    if len(stmts) != 1:
        raise QueryFailed(f"--{fmt} takes one statement, got {len(stmts)}")
    table = _arrow_result(con, stmts[0], timeout)
    _write_result(table, file, fmt)
    return int(table.num_rows)


# ------------------------------------------------------------------------------ the shell
HELP = f"""Statements end with ';'. Read-only: {ALLOWED}.
Views: traces, steps, beliefs, truth, viterbi, events, recoveries, rejects, costs; and arcs
(world, arc, from_node, to_node, type, corridor, length_m) from the dataset's world files.
.tables  list the views      .schema VIEW  its columns      .quit  leave"""


def _chunks(lines: Iterable[str]) -> Iterable[str]:
    """Statements (or dot commands) from lines: SQL accumulates until a line ends with ';'."""
    buf: list[str] = []
    for raw in lines:
        line = raw.rstrip("\n")
        if not buf and line.strip().startswith("."):
            yield line.strip()
            continue
        if not buf and not line.strip():
            continue
        buf.append(line)
        if line.rstrip().endswith(";"):
            yield "\n".join(buf)
            buf = []
    if buf and "\n".join(buf).strip():
        yield "\n".join(buf)


def _dot(con: duckdb.DuckDBPyConnection, cmd: str, out: TextIO) -> bool:
    """Run a dot command; False means leave the shell."""
    word, _, arg = cmd.partition(" ")
    if word in (".quit", ".exit", ".q"):
        return False
    if word == ".tables":
        run_sql(con, "show tables;", out)
    elif word == ".schema" and arg.strip():
        run_sql(con, f"describe {_ident(arg.strip())};", out)
    else:
        print(HELP, file=out)
    return True


def _ident(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def tty_lines(prompt: str = "sitcost> ") -> Iterable[str]:
    import readline  # noqa: F401  (line editing and history for input())

    while True:
        try:
            yield input(prompt) + "\n"
        except EOFError:
            print()
            return
        except KeyboardInterrupt:  # Ctrl-C at the prompt drops the line, as in a shell
            print()


def shell(
    con: duckdb.DuckDBPyConnection,
    lines: Iterable[str],
    out: TextIO,
    err: TextIO,
    max_rows: int = MAX_ROWS,
    timeout: float | None = None,
) -> int:
    """Run statements from ``lines`` until EOF or .quit; errors print and the shell goes on
    (also after a dot command that failed, or a statement stopped by Ctrl-C or the timeout).

    Returns 0, or 1 when some statement was refused or failed (for scripts fed on stdin).
    """
    failed = False
    for chunk in _chunks(lines):
        try:
            if chunk.startswith("."):
                if not _dot(con, chunk, out):
                    break
                continue
            run_sql(con, chunk, out, max_rows, timeout)
        except SitcostError as exc:
            print(f"sitcost sql: {exc}", file=err)
            failed = True
    return 1 if failed else 0
