"""Foxglove's TypeScript libraries reading our MCAP files (tests/js/read_traces.mjs): the
message counts per schema, each message validated against @foxglove/schemas."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

JS = Path(__file__).resolve().parent / "js"


def installed() -> bool:
    """Whether ``npm ci`` has installed the libraries (make test does it)."""
    return (JS / "node_modules" / "@mcap" / "core").is_dir()


def read_with_foxglove(node: str, files: Sequence[Path | str]) -> dict[str, Any]:
    """What read_traces.mjs says of ``files`` (``files``, ``messages`` by schema name)."""
    done = subprocess.run(
        [node, str(JS / "read_traces.mjs"), *map(str, files)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=JS,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    got: dict[str, Any] = json.loads(done.stdout)
    return got
