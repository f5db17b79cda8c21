"""Where bags are: rosbag2 folders (``metadata.yaml`` and their MCAP files) and bare ROS 2
MCAP files (profile ``ros2``)."""

from __future__ import annotations

import struct
from pathlib import Path

from pipeline.core.errors import TraceError, YamlError
from pipeline.core.yamlsafe import read_yaml

PROFILE = "ros2"


def bag_files(path: Path, label: str | None = None) -> list[Path]:
    """The MCAP files of a bag: a rosbag2 folder's, in its metadata order, or the file itself.

    TraceError naming the bag (``label``, default its path) when it is not one: a folder with
    no metadata.yaml, a metadata.yaml over the loader's bounds or malformed, storage other than
    MCAP (a ``.db3``), or a file path that is not a plain name inside the folder (the path rule:
    nothing outside the bag folder is opened, nor any file before every path is checked)."""
    path = Path(path)
    name = label or str(path)
    if path.suffix == ".db3" and not path.is_dir():
        raise TraceError(name, _DB3)
    if not path.is_dir():
        return [path]
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise TraceError(name, f"not a rosbag2 folder: no metadata.yaml ({_holds(path)})")
    try:
        doc = read_yaml(meta)
    except YamlError as exc:
        raise TraceError(name, f"rosbag2 metadata.yaml: {exc.fault}") from exc
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise TraceError(
            name, "rosbag2 metadata.yaml is malformed (no rosbag2_bagfile_information)"
        )
    storage = info.get("storage_identifier", "")
    if storage != "mcap":
        shown = repr(storage)[:40]
        raise TraceError(
            name, _DB3 if storage == "sqlite3" else f"rosbag2 storage {shown}, only 'mcap' is read"
        )
    rel = info.get("relative_file_paths")
    if not isinstance(rel, list) or not all(isinstance(r, str) for r in rel):
        raise TraceError(
            name, "rosbag2 metadata.yaml: relative_file_paths must be a list of file names"
        )
    files = [_inside(path, r, name) for r in rel]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise TraceError(name, f"rosbag2 files missing: {_listed(missing)}")
    return files


_DB3 = (
    "a rosbag2 SQLite bag (.db3): only MCAP storage is read "
    "(convert it: ros2 bag convert, storage_id mcap)"
)


def _inside(folder: Path, rel: str, name: str) -> Path:
    """A bag's file by its relative path, which must name a file inside the bag folder."""
    p = Path(rel)
    shown = repr(rel)[:80]
    if not rel or p.is_absolute() or ".." in p.parts or "\x00" in rel:
        raise TraceError(name, f"rosbag2 file path {shown} leaves the bag folder: not opened")
    full = folder / p
    try:
        full.resolve().relative_to(folder.resolve())
    except (ValueError, OSError) as exc:
        raise TraceError(
            name, f"rosbag2 file path {shown} leads outside the bag folder: not opened"
        ) from exc
    return full


def _holds(folder: Path) -> str:
    names = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
    if not names:
        return "the folder is empty"
    return f"it holds {_listed(names)}"


def _listed(names: list[str], most: int = 5) -> str:
    shown = ", ".join(n[:60] for n in names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def is_bag(path: Path) -> bool:
    """A rosbag2 folder, or an MCAP file whose header names the ``ros2`` profile."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        return False
    if head[:8] != b"\x89MCAP0\r\n" or len(head) < 22 or head[8] != 0x01:
        return False
    (n,) = struct.unpack_from("<I", head, 17)
    return head[21 : 21 + n] == PROFILE.encode()
