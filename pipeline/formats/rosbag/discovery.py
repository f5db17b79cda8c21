"""Where bags are: rosbag2 folders (``metadata.yaml`` and their MCAP files) and bare ROS 2
MCAP files (profile ``ros2``)."""

from __future__ import annotations

import struct
from pathlib import Path

import yaml

from pipeline.core.errors import TraceError

PROFILE = "ros2"


def bag_files(path: Path) -> list[Path]:
    """The MCAP files of a bag: a rosbag2 folder's, in its metadata order, or the file itself."""
    path = Path(path)
    if not path.is_dir():
        return [path]
    meta = path / "metadata.yaml"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        storage = str(info.get("storage_identifier", ""))
        rel = [str(r) for r in info["relative_file_paths"]]
    except OSError as exc:
        raise TraceError(
            path, f"not a rosbag2 folder (cannot read metadata.yaml: {exc.strerror})"
        ) from exc
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise TraceError(path, f"rosbag2 metadata.yaml is malformed ({exc!r})") from exc
    if storage != "mcap":
        raise TraceError(path, f"rosbag2 storage {storage!r}, only 'mcap' is read")
    files = [path / r for r in rel]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise TraceError(path, f"rosbag2 files missing: {', '.join(missing)}")
    return files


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
