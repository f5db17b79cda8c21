"""Which recovery a trace gets.

A ROS 2 bag is recovered on its own arc-position model (``arcs``) unless it says otherwise in
its custom data (``sitcost.recovery: cells``, ``arcs`` or ``route``), or was written by
sitcost's simulator (it carries ``sitcost.seed``): that robot moves from cell centre to cell
centre of the paper's 1 m grid and its truth is in the paper's states, so its bags keep the
paper's recovery, as native traces do (``cells``: Viterbi paths over the cells,
stages/traversals.py). ``route`` is ``arcs`` with the route server's feedback as evidence.
"""

from __future__ import annotations

from typing import Any

import orjson

METHODS = ("auto", "arcs", "route", "cells")
BAG_FORMATS = ("rosbag2", "ros2-mcap")


def recovery_method(row: dict[str, Any], setting: str = "auto") -> str:
    """``arcs``, ``route`` or ``cells`` for a trace (its traces row), given the setting
    (METHODS; ``route`` = arcs with the route server's feedback as evidence)."""
    if setting not in METHODS:
        raise ValueError(f"bag recovery {setting!r}: expected one of {METHODS}")
    meta = orjson.loads(str(row["meta"])) if row.get("meta") else {}
    if meta.get("format") not in BAG_FORMATS:
        return "cells"
    if setting != "auto":
        return setting
    own = meta.get("sitcost.recovery")
    if own in ("arcs", "route", "cells"):
        return str(own)
    return "cells" if "sitcost.seed" in meta else "arcs"
