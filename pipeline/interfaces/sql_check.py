"""Which statements the SQL shell may run: DuckDB parses each one, and only queries pass.

Allowed: SELECT (with DESCRIBE, SHOW, SUMMARIZE, FROM-first and VALUES, which parse as SELECT),
EXPLAIN of a query, and the catalog PRAGMAs (table_info, show_tables, ...). A SELECT is checked
down its whole statement tree (DuckDB's ``json_serialize_sql``): a write nested in a CTE or a
subquery is refused too. This is the shell's first lock; the second is DuckDB's own
configuration (pipeline.interfaces.sql_shell.open_readonly).
"""

from __future__ import annotations

import json
import re
from typing import Any

import duckdb

from pipeline.core.errors import QueryRefused, SitcostError

__all__ = ["ALLOWED", "QueryFailed", "one_line", "statements"]

ALLOWED = "SELECT, EXPLAIN <query>, DESCRIBE, SHOW, SUMMARIZE, PRAGMA table_info/show_tables"
_CATALOG_PRAGMAS = (
    "table_info",
    "show",
    "show_tables",
    "show_tables_expanded",
    "database_list",
    "version",
    "platform",
)
_PRAGMA = re.compile(r"^\s*pragma\s+(\w+)", re.IGNORECASE)
_EXPLAIN = re.compile(r"^\s*explain(\s+analy[sz]e)?\s+", re.IGNORECASE)
_WHAT_IT_DOES = {
    "INSERT": "writes rows",
    "UPDATE": "writes rows",
    "DELETE": "writes rows",
    "CREATE": "creates an object",
    "DROP": "drops an object",
    "ALTER": "changes an object",
    "COPY": "reads or writes files",
    "EXPORT": "writes files",
    "ATTACH": "opens a database file",
    "DETACH": "detaches a database",
    "SET": "changes a setting",
    "VARIABLE_SET": "changes a setting",
    "LOAD": "loads or installs an extension",
    "CALL": "calls a procedure",
    "TRANSACTION": "starts or ends a transaction",
    "PREPARE": "prepares a statement",
    "EXECUTE": "executes a prepared statement",
    "MULTI": "runs several actions",
}


class QueryFailed(SitcostError):
    """A statement that is allowed failed in DuckDB (syntax, unknown column, ...)."""


# Query nodes a read may hold; DuckDB also nests INSERT/UPDATE/DELETE/MERGE ... RETURNING as
# CTEs or subqueries of a SELECT, which therefore parses as a SELECT at the top.
_READ_NODES = frozenset({"SELECT_NODE", "SET_OPERATION_NODE", "RECURSIVE_CTE_NODE", "CTE_NODE"})


def _query_nodes(tree: object, acc: set[str]) -> set[str]:
    """Every query-node type (``*_NODE``) anywhere in DuckDB's JSON statement tree."""
    if isinstance(tree, dict):
        kind = tree.get("type")
        if isinstance(kind, str) and kind.endswith("_NODE"):
            acc.add(kind)
        for v in tree.values():
            _query_nodes(v, acc)
    elif isinstance(tree, list):
        for v in tree:
            _query_nodes(v, acc)
    return acc


def _tree_refusal(query: str) -> str | None:
    """Why a statement that parses as a SELECT may not run: a writing node anywhere in its tree
    (``WITH t AS (DELETE ... RETURNING *) SELECT ...``), or a tree DuckDB cannot serialise."""
    con = duckdb.connect(":memory:")
    try:
        doc = json.loads(con.execute("select json_serialize_sql($q)", {"q": query}).fetchone()[0])  # type: ignore[index]
    except (duckdb.Error, TypeError, ValueError):
        return "a statement whose parts cannot be checked"
    finally:
        con.close()
    if doc.get("error"):
        return "a statement whose parts cannot be checked"
    bad = sorted(_query_nodes(doc, set()) - _READ_NODES)
    if bad:
        verb = bad[0].removesuffix("_NODE").removesuffix("_QUERY").replace("_", " ")
        return f"{verb} inside a query {_WHAT_IT_DOES.get(verb, 'is not a read')}"
    return None


def _refusal(stmt: Any) -> str | None:
    """Why a parsed statement may not run, or None when it is a read-only query.

    A SELECT is checked down its whole tree (CTEs, subqueries), not only at the top."""
    kind = stmt.type.name
    if kind == "SELECT":
        return _tree_refusal(stmt.query)
    if kind == "EXPLAIN":
        inner = _EXPLAIN.sub("", stmt.query, count=1)
        try:
            parsed = duckdb.connect(":memory:").extract_statements(inner)
        except duckdb.Error:
            return "EXPLAIN of something that is not a query"
        bad = [s for s in parsed if s.type.name != "SELECT"]
        if bad:
            return f"EXPLAIN of an {bad[0].type.name} statement"
        return next((w for w in (_tree_refusal(s.query) for s in parsed) if w), None)
    if kind == "PRAGMA":
        m = _PRAGMA.match(stmt.query)
        name = m.group(1).lower() if m else "?"
        return None if name in _CATALOG_PRAGMAS else f"PRAGMA {name} is not a catalog query"
    return f"{kind} {_WHAT_IT_DOES.get(kind, 'is not a query')}"


def statements(con: duckdb.DuckDBPyConnection, sql: str) -> list[Any]:
    """The statements of ``sql`` parsed by DuckDB; QueryRefused if any is not read-only."""
    try:
        parsed = con.extract_statements(sql)
    except duckdb.Error as exc:
        raise QueryFailed(one_line(exc)) from exc
    for stmt in parsed:
        why = _refusal(stmt)
        if why is not None:
            raise QueryRefused(f"refused: {why}; this shell is read-only (allowed: {ALLOWED})")
    return list(parsed)


def one_line(exc: BaseException) -> str:
    """DuckDB's message on one line (its errors add the offending line and a caret)."""
    return " ".join(str(exc).split("\nLINE ")[0].split())
