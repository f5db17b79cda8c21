"""Which recovery a trace gets."""

from __future__ import annotations

import orjson
import pytest

from pipeline.stages.recover import recovery_method


def _row(**meta: str) -> dict[str, str]:
    return {"meta": orjson.dumps(meta).decode()}


def test_bags_get_their_own_arc_model_and_native_traces_the_cells() -> None:
    assert recovery_method(_row(format="rosbag2")) == "arcs"
    assert recovery_method(_row(format="ros2-mcap")) == "arcs"
    assert recovery_method(_row()) == "cells"  # a native trace
    assert recovery_method(_row(format="rosbag2", **{"sitcost.seed": "7"})) == "cells"
    assert recovery_method(_row(format="rosbag2", **{"sitcost.recovery": "cells"})) == "cells"
    assert recovery_method(_row(format="rosbag2"), "cells") == "cells"
    assert recovery_method(_row(), "arcs") == "cells"  # a native trace has no cloud
    with pytest.raises(ValueError, match="bag recovery"):
        recovery_method(_row(format="rosbag2"), "best")
