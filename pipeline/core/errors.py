"""The project's exceptions. Every message names the file (or object) and the fault in one line."""

from __future__ import annotations


class SitcostError(Exception):
    """Base class of every error this package raises on purpose."""


class WorldSpecError(SitcostError):
    """A world spec file is malformed or inconsistent."""


class SiteFileError(SitcostError):
    """A site's file (a nav2_route GeoJSON graph, a map-server map) is malformed or inconsistent."""


class RecipeError(SitcostError):
    """A dataset recipe is malformed."""


class TraceError(SitcostError):
    """An MCAP trace cannot be read or interpreted (corrupt, truncated, foreign, wrong schema)."""

    def __init__(self, path: object, fault: str) -> None:
        self.path = str(path)
        self.fault = fault
        super().__init__(f"{self.path}: {fault}")


class YamlError(SitcostError):
    """A YAML file or text is refused: too large, too deep, too many nodes once its aliases are
    expanded, aliases where none are allowed, not UTF-8 text, or not valid YAML."""

    def __init__(self, path: object, fault: str) -> None:
        self.path = str(path)
        self.fault = fault
        super().__init__(f"{self.path}: {fault}")


class SchemaError(SitcostError):
    """A table or message does not match its declared schema."""


class LookupFileError(SitcostError):
    """A cost lookup file is missing, corrupt or of the wrong shape."""


class QueryRefused(SitcostError):
    """An ad hoc SQL statement would write, or read outside the data folders."""


class GridMapError(SitcostError):
    """A grid map or scenario file (or a map spec) is malformed."""


class ClusterError(SitcostError):
    """A Dask scheduler spec is malformed, or the scheduler cannot be reached."""


class UsageError(SitcostError):
    """A command's arguments cannot be used (a missing input, duplicate trace ids, a value out
    of range)."""


class DataLocked(SitcostError):
    """Another run holds the data root's lock (and this one was told not to wait)."""
