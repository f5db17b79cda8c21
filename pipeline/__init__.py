"""sitcost: learn situation-dependent arc costs from a robot's uncertain execution logs."""

from functools import cache

__all__ = ["__version__"]


@cache
def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sitcost")  # the installed distribution's, from pyproject.toml
    except PackageNotFoundError:  # running from a checkout that was never installed
        return "0+unknown"


def __getattr__(name: str) -> str:
    # ``__version__`` is looked up when asked for: importlib.metadata costs every command
    # (``sitcost sql``, ``--help``) more than DuckDB's own import
    if name == "__version__":
        return _version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
