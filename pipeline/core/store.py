"""A data root on object storage: ``s3://bucket/prefix``, through fsspec (s3fs).

The endpoint and credentials come from the environment as every AWS client reads them
(``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_REGION`` /
``AWS_DEFAULT_REGION``, profiles); they are never kept in a Store's text, a table or a message.

Every name a Store takes or gives is relative to its root, with POSIX separators
(``raw/a.mcap``, ``manifests/ingest/a.json``). An object is written whole by one PUT, so a
reader sees the old object or the new one, never a part: that is the object store's atomic
write (no rename). Conditional PUTs (``If-None-Match: *``, ``If-Match: <etag>``) give the lock.
"""

from __future__ import annotations

import contextlib
import posixpath
import re
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any
from urllib.parse import urlsplit

from pipeline.core.errors import UsageError

if TYPE_CHECKING:
    import duckdb
    import pyarrow.fs

__all__ = ["SCHEMES", "Stat", "Store", "is_url", "open_store"]

SCHEMES = ("s3",)
_URL = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*)://")
# S3's bucket naming rules (3-63 of a-z 0-9 . -, a letter or digit at each end)
_BUCKET = re.compile(r"[a-z0-9][a-z0-9.-]{1,61}[a-z0-9]")


def is_url(text: str) -> bool:
    """``text`` names an object-store root (a scheme of :data:`SCHEMES`)."""
    m = _URL.match(text)
    return m is not None and m.group(1).lower() in SCHEMES


@dataclass(frozen=True)
class Stat:
    """An object's size in bytes and its tag (the ETag: changes whenever its bytes do)."""

    size: int
    tag: str


class Store:
    """One data root on object storage: ``s3://bucket/prefix`` (prefix may be empty)."""

    def __init__(self, url: str, fs: Any = None) -> None:
        parts = urlsplit(url)
        if parts.scheme.lower() not in SCHEMES:
            raise UsageError(f"{url}: not an object-store URL ({', '.join(SCHEMES)}://)")
        if parts.query or parts.fragment or parts.username or parts.password:
            raise UsageError(
                f"{parts.scheme}://{parts.hostname or ''}/...: a data root URL is "
                "s3://bucket/prefix, nothing after it (credentials come from the environment)"
            )
        bucket = parts.netloc
        if not _BUCKET.fullmatch(bucket):
            raise UsageError(f"{url}: {bucket!r} is not a bucket name")
        prefix = parts.path.strip("/")
        if any(p in ("", ".", "..") for p in prefix.split("/")) and prefix:
            raise UsageError(f"{url}: empty, '.' or '..' parts in the prefix")
        self.bucket = bucket
        self.prefix = prefix
        self.url = f"s3://{bucket}/{prefix}".rstrip("/")
        self._fs = fs

    def __repr__(self) -> str:
        return f"Store({self.url!r})"

    def __str__(self) -> str:
        return self.url

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Store) and other.url == self.url

    def __hash__(self) -> int:
        return hash(self.url)

    def __getstate__(self) -> dict[str, Any]:
        # a worker makes its own client (a filesystem holds connections); only the URL travels
        return {"url": self.url}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["url"])  # type: ignore[misc]

    @property
    def fs(self) -> Any:
        """The fsspec filesystem (s3fs.S3FileSystem), made on first use."""
        if self._fs is None:
            import s3fs

            # no listings cache: another writer's objects must be seen at once
            self._fs = s3fs.S3FileSystem(use_listings_cache=False, skip_instance_cache=True)
        return self._fs

    def key(self, name: str) -> str:
        """The full key (bucket/prefix/name) of a root-relative name."""
        name = _relative(name)
        return posixpath.join(self.bucket, self.prefix, name) if name else self._base()

    def url_of(self, name: str) -> str:
        """``s3://bucket/prefix/name``: what polars, DuckDB and pyarrow are given."""
        return f"s3://{self.key(name)}"

    def _base(self) -> str:
        return posixpath.join(self.bucket, self.prefix) if self.prefix else self.bucket

    # reading
    def list(self, folder: str = "") -> dict[str, Stat]:
        """Every object under ``folder`` (recursively): root-relative name -> Stat, sorted."""
        base = self._base() + "/"
        top = self.key(folder)
        try:
            found = self.fs.find(top, detail=True)
        except FileNotFoundError:
            return {}
        out = {}
        for k, info in sorted(found.items()):
            if info.get("type") != "file" or not k.startswith(base):
                continue
            out[k[len(base) :]] = Stat(int(info["size"]), str(info.get("ETag", "")).strip('"'))
        return out

    def stat(self, name: str) -> Stat | None:
        """The object's Stat, or None when there is none."""
        try:
            info = self.fs.info(self.key(name))
        except FileNotFoundError:
            return None
        if info.get("type") != "file":
            return None
        return Stat(int(info["size"]), str(info.get("ETag", "")).strip('"'))

    def exists(self, name: str) -> bool:
        return self.stat(name) is not None

    def read_bytes(self, name: str) -> bytes:
        """The object's bytes; FileNotFoundError when there is none."""
        data: bytes = self.fs.cat_file(self.key(name))
        return data

    def open(self, name: str) -> IO[bytes]:
        """A seekable binary reader of the object: range reads, not a download."""
        f: IO[bytes] = self.fs.open(self.key(name), "rb")
        return f

    def get(self, name: str, dest: Path) -> None:
        """Download the object to a local file (its folder made)."""
        dest.parent.mkdir(parents=True, exist_ok=True)
        self.fs.get_file(self.key(name), str(dest))

    # writing: each a whole object
    def write_bytes(self, name: str, data: bytes) -> None:
        """PUT the object whole (it replaces any object of that name)."""
        self.fs.pipe_file(self.key(name), data)

    def put(self, src: Path, name: str) -> None:
        """Upload a local file as the object ``name`` (whole, as one object)."""
        self.fs.put_file(str(src), self.key(name))

    def create(self, name: str, data: bytes) -> bool:
        """PUT the object only if there is none (If-None-Match: *): True when this call made it."""
        try:
            self.fs.pipe_file(self.key(name), data, IfNoneMatch="*")
        except FileExistsError:
            return False
        except OSError as exc:  # s3fs gives 412 and 409 (a concurrent conditional PUT) as these
            if _precondition(exc):
                return False
            raise
        return True

    def replace(self, name: str, data: bytes, tag: str) -> bool:
        """PUT the object only if its tag is still ``tag`` (If-Match): True when it was."""
        try:
            self.fs.pipe_file(self.key(name), data, IfMatch=f'"{tag}"')
        except (FileExistsError, FileNotFoundError):
            return False
        except OSError as exc:
            if _precondition(exc):
                return False
            raise
        return True

    def delete(self, name: str) -> None:
        """Remove the object if there is one."""
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm_file(self.key(name))

    def delete_folder(self, folder: str) -> None:
        """Remove every object under ``folder``."""
        names = list(self.list(folder))
        if names:
            self.fs.rm([self.key(n) for n in names])

    # clients
    def pyarrow_fs(self) -> pyarrow.fs.FileSystem:
        """A pyarrow filesystem on this store (paths: :meth:`key`)."""
        import pyarrow.fs as pafs

        return pafs.PyFileSystem(pafs.FSSpecHandler(self.fs))

    def register(self, con: duckdb.DuckDBPyConnection) -> None:
        """Let a DuckDB connection read ``s3://`` paths through this store's filesystem."""
        con.register_filesystem(self.fs)


def _relative(name: str) -> str:
    name = name.strip("/")
    if any(p in (".", "..") for p in name.split("/")):
        raise UsageError(f"{name}: '.' or '..' in an object name")
    return name


def _precondition(exc: OSError) -> bool:
    """A conditional PUT refused: 412 (the condition failed) or 409 (a concurrent one won)."""
    response = getattr(exc.__cause__, "response", None) or {}
    code = str(response.get("Error", {}).get("Code", ""))
    status = response.get("ResponseMetadata", {}).get("HTTPStatusCode")
    return code in ("PreconditionFailed", "ConditionalRequestConflict") or status in (409, 412)


def open_store(text: str) -> Store:
    """The Store that an ``s3://`` data root URL names (UsageError for another)."""
    return Store(text)
