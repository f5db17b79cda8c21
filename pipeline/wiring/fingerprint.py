"""Fingerprints of the code a stage runs, for its manifest key (instead of hand-bumped versions).

A stage's code is its root modules and every ``pipeline`` module they import, directly or
through each other (read statically from the sources, imports inside functions included; a
package imported by name counts as its ``__init__``, a module inside it as that module alone),
plus the data files its code reads as part of itself (the MCAP channel schemas for ingest).
Editing any of them changes the key, so the stage reruns; editing a module the stage does not
import leaves it alone. The whole-dataset steps that make runs (training, the report) get the
same: ``python -m pipeline.wiring.fingerprint train`` prints ``step_code("train")``, which the
Makefile keeps as a stamp that the step's output depends on.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import inspect
from collections.abc import Callable, Iterable, Iterator
from functools import cache
from pathlib import Path

from pipeline.core import paths


def module_file(module: str) -> Path:
    """The source file of a module named by its path under pipeline/ ("stages/ingest"): its
    .py file, or a package's __init__.py."""
    file = paths.PACKAGE / f"{module}.py"
    return file if file.is_file() else paths.PACKAGE / module / "__init__.py"


def _is_package(module: str) -> bool:
    return not (paths.PACKAGE / f"{module}.py").is_file()


def _statements(body: list[ast.stmt]) -> Iterator[ast.AST]:
    """The statements of a body and of the bodies nested in them (an import is a statement:
    the expressions, most of a tree's nodes, need no visit)."""
    for node in body:
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            sub = getattr(node, field, None)
            if isinstance(sub, list):
                yield from _statements(sub)


@cache  # a run keys three stages, whose closures share most modules
def _imports(module: str) -> frozenset[str]:
    """The pipeline modules one module's source imports (at top level or inside functions)."""
    tree = ast.parse(module_file(module).read_bytes(), filename=str(module_file(module)))
    here = module if _is_package(module) else module.rpartition("/")[0]
    found: set[str] = set()
    for node in _statements(tree.body):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package of this module, level - 1 up
                up = here.split("/")[: len(here.split("/")) - node.level + 1] if here else []
                base = ".".join(["pipeline", *up, *([base] if base else [])])
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name.startswith("pipeline."):
                mod = name.removeprefix("pipeline.").replace(".", "/")
                if module_file(mod).is_file():
                    found.add(mod)
    return frozenset(found)


@cache
def closure(roots: tuple[str, ...]) -> tuple[str, ...]:
    """The roots and every pipeline module they import, transitively, sorted."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        mod = todo.pop()
        if mod not in seen:
            seen.add(mod)
            todo += sorted(_imports(mod) - seen)
    return tuple(sorted(seen))


def fingerprint(
    roots: tuple[str, ...],
    data: Iterable[Path] = (),
    functions: Iterable[Callable[..., object] | tuple[str, str]] = (),
) -> str:
    """16 hex digits of SHA-256 over the sources of ``closure(roots)``, the ``data`` files and
    the source of ``functions`` (stage glue that lives in a module shared with other code: a
    function, or (module, name) of a top-level function read from its source file)."""
    h = hashlib.sha256()
    for mod in closure(roots):
        h.update(f"{mod}\0".encode())
        h.update(module_file(mod).read_bytes())
    for f in sorted(data):
        h.update(f"{f.parent.name}/{f.name}\0".encode())
        h.update(f.read_bytes())
    for fn in functions:
        if isinstance(fn, tuple):
            h.update(f"{fn[0]}:{fn[1]}\0{_glue(*fn)}".encode())
        else:
            h.update(f"{fn.__qualname__}\0{inspect.getsource(fn)}".encode())
    return h.hexdigest()[:16]


# make's whole-dataset steps: (root modules, the files their code reads as its own). The SQL is
# every sql/*.sql (small files: an edit to one the step does not run reruns it, in seconds).
def _sql() -> list[Path]:
    return sorted(paths.SQL.glob("*.sql"))


def _report_files() -> list[Path]:
    return _sql() + sorted((paths.PACKAGE / "interfaces" / "report" / "templates").iterdir())


def _glue(module: str, name: str) -> str:
    """The source of a top-level function of a module, read statically (as the closure is)."""
    text = module_file(module).read_text()
    for node in ast.parse(text).body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return ast.get_source_segment(text, node) or ""
    raise KeyError(f"{module} has no function {name}")


# (root modules, the files their code reads as its own, (module, function) of its shell)
STEPS: dict[str, tuple[tuple[str, ...], Callable[[], list[Path]], tuple[tuple[str, str], ...]]] = {
    "train": (("stages/train",), _sql, (("wiring/shells", "train_stage"),)),
    "report": (("interfaces/report/build",), _report_files, ()),
}


def step_code(step: str) -> str:
    """Fingerprint of the code of one of make's whole-dataset steps (STEPS): its closure, its
    files and the source of its shell (which writes its outputs)."""
    roots, data, glue = STEPS[step]
    return fingerprint(roots, data(), glue)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="print a make step's code fingerprint")
    parser.add_argument("step", choices=sorted(STEPS))
    print(step_code(parser.parse_args().step))
