"""The one YAML loader of the project: every YAML it reads (bag metadata, a bag's rosbag2
metadata record, rosbag.yaml, recipes, world, site and map files) goes through it.

A safe loader (libyaml's where built), behind bounds checked before any object is built: the
text's size, the nesting depth and the number of nodes once aliases are expanded (an anchor
bomb of a few KB names billions), read from the parser's event stream. A refusal or a syntax
error is a YamlError naming the file and the fault on one line of bounded length.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from pipeline.core.errors import YamlError

__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "MAX_REASON_FAULT", "load_yaml", "read_yaml"]

MAX_BYTES = 8 * 1024 * 1024  # the largest YAML file read (a site's world spec is ~100 KB)
MAX_DEPTH = 64  # nesting of mappings and sequences
MAX_NODES = 1_000_000  # scalars and collections, every alias counted as what it stands for
_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
MAX_REASON_FAULT = 240  # characters of a fault (the parser's message quoted, shortened)


def read_yaml(
    path: Path | str,
    *,
    max_bytes: int = MAX_BYTES,
    max_depth: int = MAX_DEPTH,
    aliases: bool = True,
) -> Any:
    """The parsed content of a YAML file; its size is checked before it is read."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise YamlError(p, f"{size} bytes, over the limit of {max_bytes} for a YAML file")
        data = p.read_bytes()
    except OSError as exc:
        raise YamlError(p, f"cannot read ({exc.strerror})") from exc
    return load_yaml(data, str(p), max_bytes=max_bytes, max_depth=max_depth, aliases=aliases)


def load_yaml(
    data: str | bytes,
    origin: str,
    *,
    max_bytes: int = MAX_BYTES,
    max_depth: int = MAX_DEPTH,
    max_nodes: int = MAX_NODES,
    aliases: bool = True,
) -> Any:
    """The parsed content of YAML text; ``origin`` names it in errors. ``aliases``: whether
    anchors may be referred to at all (within the node bound)."""
    if len(data) > max_bytes:
        raise YamlError(origin, f"{len(data)} bytes, over the limit of {max_bytes} for YAML")
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise YamlError(origin, f"not UTF-8 text (byte {exc.start})") from exc
    else:
        text = data
    if "\x00" in text:
        raise YamlError(origin, "binary data (a NUL character), not YAML text")
    try:
        _check_events(text, origin, max_depth, max_nodes, aliases)
        return yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError as exc:
        raise YamlError(origin, _short(f"not valid YAML ({exc})")) from exc


def _check_events(text: str, origin: str, max_depth: int, max_nodes: int, aliases: bool) -> None:
    """Refuse the text before it is built: depth, and nodes with aliases expanded."""
    open_: list[list[Any]] = []  # per open collection: [anchor, nodes so far]
    size: dict[str, int] = {}  # anchor -> nodes it stands for
    total = 0
    for ev in yaml.parse(text, Loader=_LOADER):
        if isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
            open_.append([ev.anchor, 1])
            if len(open_) > max_depth:
                raise YamlError(origin, f"nested deeper than {max_depth} levels")
            total += 1
            continue
        if isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
            anchor, n = open_.pop()
            if anchor is not None:
                size[anchor] = n
            if open_:
                open_[-1][1] += n
            continue
        if isinstance(ev, yaml.ScalarEvent):
            n = 1
            if ev.anchor is not None:
                size[ev.anchor] = 1
        elif isinstance(ev, yaml.AliasEvent):
            if not aliases:
                raise YamlError(origin, "YAML aliases are not allowed here")
            n = size.get(ev.anchor or "", 1)
        else:
            continue
        total += n
        if open_:
            open_[-1][1] += n
        if total > max_nodes:
            raise YamlError(
                origin,
                f"more than {max_nodes} nodes once its aliases are expanded (an anchor bomb?)",
            )


def _short(text: str) -> str:
    one = " ".join(text.split())
    return one if len(one) <= MAX_REASON_FAULT else one[: MAX_REASON_FAULT - 3] + "..."
