"""Every path the project reads or writes, in one place.

The data root defaults to ``data/<dataset>`` under the repository and is overridden with the
``SITCOST_DATA`` environment variable or the ``--data`` option of every command: a path, a
``file://`` URL of one (:func:`data_root`), or an object-store root ``s3://bucket/prefix``
(:func:`data_location`).
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlsplit

from pipeline.core.errors import UsageError
from pipeline.core.store import Store, is_url

PACKAGE = Path(__file__).resolve().parents[1]
REPO = PACKAGE.parent
WORLDS = REPO / "datasets" / "worlds"
RECIPES = REPO / "datasets" / "recipes"
SCHEMAS = REPO / "schemas"
SQL = REPO / "sql"
REPORTS = REPO / "reports"
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"


# A trace id is a partition value (trace=<id>) and a file name (manifests/<stage>/<id>.json):
# only characters that no reader (DuckDB, Polars, pyarrow.dataset) decodes or treats as a
# separator, escape or glob, and short enough for a temporary name beside it (NAME_MAX 255).
_SAFE_ID = re.compile(r"[A-Za-z0-9_.-]{1,80}")
_UNSAFE_CHAR = re.compile(r"[^A-Za-z0-9_.-]")


def safe_trace_id(stem: str) -> str:
    """The trace id of a file stem: the stem itself when it is 1-80 characters of
    ``A-Za-z0-9_.-``, else its safe characters (others as ``_``, at most 60) + ``~`` + 16 hex
    digits of its SHA-256. ``~`` appears only in such ids, so two stems never share an id.
    """
    if _SAFE_ID.fullmatch(stem) and stem not in (".", ".."):
        return stem
    digest = hashlib.sha256(stem.encode("utf-8", "surrogateescape")).hexdigest()[:16]
    return f"{_UNSAFE_CHAR.sub('_', stem)[:60]}~{digest}"


def spec_path(name_or_path: str | Path, folder: Path) -> Path:
    """A spec file named by a bare name (``folder/<name>.yaml``) or by a path (anything with a
    suffix)."""
    p = Path(name_or_path)
    return p if p.suffix else folder / f"{name_or_path}.yaml"


# a URL scheme: letters, digits, + - . after a letter, then "://" (a Windows drive "C:\\" is none)
_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*)://")


def data_root(text: str) -> Path:
    """The data root that ``--data`` or $SITCOST_DATA names: a path, or ``file:///abs/path``
    (``file://localhost/abs/path``; percent-escapes decoded). UsageError for any other URL
    (object storage is not supported yet) or a file URL of another host."""
    m = _SCHEME.match(text)
    if m is None:
        return Path(text)
    scheme = m.group(1).lower()
    if scheme != "file":
        raise UsageError(
            f"{text}: {scheme}:// data roots (object storage) are not supported yet: "
            "give a local path or a file:// URL"
        )
    url = urlsplit(text)
    if url.netloc not in ("", "localhost"):
        raise UsageError(f"{text}: a file:// URL of another host ({url.netloc}): give a local path")
    if url.query or url.fragment or not url.path:
        raise UsageError(f"{text}: a file:// data root is file:///absolute/path, nothing after it")
    return Path(unquote(url.path))


def data_location(text: str) -> Path | Store:
    """The data root that ``--data`` or $SITCOST_DATA names: a Store for ``s3://bucket/prefix``,
    else a local path as :func:`data_root` reads it."""
    return Store(text) if is_url(text) else data_root(text)


def default_data() -> str:
    """The data root as given: $SITCOST_DATA, else ``data/default`` in the repository (a
    command's --data default, read by :func:`data_root` with what the command line gives)."""
    return os.environ.get("SITCOST_DATA") or str(REPO / "data" / "default")


def default_root() -> Path:
    """The data root: :func:`default_data` as :func:`data_root` reads it."""
    return data_root(default_data())


@dataclass(frozen=True)
class DataPaths:
    """The folders of one dataset, each a stage's output (Hive-partitioned by trace)."""

    root: Path

    @property
    def raw(self) -> Path:
        return self.root / "raw"

    @property
    def traces(self) -> Path:
        return self.root / "traces"

    @property
    def steps(self) -> Path:
        return self.root / "steps"

    @property
    def beliefs(self) -> Path:
        return self.root / "beliefs"

    @property
    def truth(self) -> Path:
        return self.root / "truth"

    @property
    def viterbi(self) -> Path:
        return self.root / "viterbi"

    @property
    def events(self) -> Path:
        return self.root / "events"

    @property
    def health(self) -> Path:
        return self.root / "health"

    @property
    def recoveries(self) -> Path:
        return self.root / "recoveries"

    @property
    def rejects(self) -> Path:
        return self.root / "rejects"

    @property
    def worlds(self) -> Path:
        """World spec texts attached to traces, stored by world hash."""
        return self.root / "worlds"

    @property
    def manifests(self) -> Path:
        return self.root / "manifests"

    @property
    def compact(self) -> Path:
        """The compacted layer that queries, training and reports read (pipeline.formats.compact)."""
        return self.root / "compact"

    @property
    def models(self) -> Path:
        return self.root / "models"

    @property
    def costs(self) -> Path:
        return self.models / "costs.parquet"

    @property
    def trees(self) -> Path:
        return self.models / "trees"

    def partition(self, table: Path, trace: str) -> Path:
        """The partition folder of one trace in a stage's table."""
        return table / f"trace={trace}"

    def manifest(self, stage: str, trace: str) -> Path:
        """The per-trace manifest a stage writes last; make's target for that stage."""
        return self.manifests / stage / f"{trace}.json"
