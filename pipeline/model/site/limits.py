"""How large a site the import takes on: checked before anything is allocated for it.

A route graph is read as text whole (parsed, about 10 bytes of memory per byte of GeoJSON), and
its world compiles to about one POMDP cell per metre of arc, so the file sizes, the site's extent
and its total arc length bound the import's memory (within 1 GiB at the defaults).
Each limit can be raised in the ``--extra`` file (``limits: {max_cells: 200000}``); the error
that a limit stops an import with names that key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from pipeline.core import yamlsafe
from pipeline.core.errors import SiteFileError, YamlError
from pipeline.model.world import MAX_SITE_CELLS

MAX_COORD_M = 1e9  # a node coordinate beyond this is not a site's (float32 keeps ~100 m there)
MAX_YAML_BYTES = 1 << 20  # a map YAML or an extra file
MAX_YAML_DEPTH = 32  # nested mappings and lists in one


def finite(v: Any) -> float | None:
    """A finite number as yaml-cpp would read it (PyYAML takes 1e-9, without a dot, as text),
    else None."""
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        return None
    try:
        x = float(v)
    except (ValueError, OverflowError):
        return None
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class ImportLimits:
    """Bounds of one import (see the module doc)."""

    max_graph_bytes: int = 8 << 20  # the GeoJSON file (a 10,000-node graph is ~3 MB)
    max_map_bytes: int = 64 << 20  # the PGM image file
    max_map_cells: int = 64_000_000  # width x height of the map image
    max_extent_m: float = 10_000.0  # the larger side of the nodes' bounding box
    max_cells: int = MAX_SITE_CELLS  # POMDP cells: about one per metre of arc, plus the nodes

    @classmethod
    def from_extra(cls, raw: Any, where: str) -> ImportLimits:
        """The limits an extra file's ``limits`` mapping sets (the others default)."""
        if raw is None:
            return cls()
        if not isinstance(raw, dict):
            raise SiteFileError(f"{where}: limits must be a mapping of limit names to numbers")
        known = {f.name: f for f in fields(cls)}
        out = cls()
        for key, value in raw.items():
            if key not in known:
                raise SiteFileError(f"{where}: limits.{key} is not one of {sorted(known)}")
            x = finite(value)
            if x is None or x <= 0:
                raise SiteFileError(f"{where}: limits.{key} must be a positive number")
            value_of: dict[str, Any] = {key: int(x) if known[key].type == "int" else x}
            out = replace(out, **value_of)
        return out

    def changed(self) -> dict[str, int | float]:
        """The limits that differ from the defaults (recorded in the world spec)."""
        base = ImportLimits()
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if getattr(self, f.name) != getattr(base, f.name)
        }


def read_bounded(path: Path, what: str, limit: str, limits: ImportLimits) -> bytes:
    """A site file's bytes, its size checked against ``limits.<limit>`` before it is read;
    ``what`` names it in errors ("graph file", "map image")."""
    bound = getattr(limits, limit)
    try:
        size = Path(path).stat().st_size
        if size > bound:
            raise too_large(path, f"the {what} is {size} bytes", limit, bound)
        return Path(path).read_bytes()
    except OSError as exc:
        raise SiteFileError(f"{path}: cannot read the {what} ({exc.strerror})") from exc


def too_large(path: object, fact: str, limit: str, value: float) -> SiteFileError:
    """The error of an input over a limit: the fact, the limit and how to raise it."""
    return SiteFileError(
        f"{path}: {fact}, over limits.{limit} = {value:.6g}"
        " (raise it in the --extra file if the site is really this large)"
    )


def load_yaml(path: Path, what: str) -> Any:
    """A small YAML file (a map's, the extra file) through the project's bounded loader: at
    most MAX_YAML_BYTES, MAX_YAML_DEPTH deep, no aliases (nothing in these files needs one)."""
    try:
        return yamlsafe.read_yaml(
            path, max_bytes=MAX_YAML_BYTES, max_depth=MAX_YAML_DEPTH, aliases=False
        )
    except YamlError as exc:
        raise SiteFileError(f"{exc} ({what} file)") from exc
