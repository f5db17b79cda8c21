"""Fuzzing the per-trace stages: real traces damaged at random (bit flips, cuts, zeroed runs,
inflated lengths, inserted and deleted bytes, a message field replaced by any JSON value) go
through the real run next to good traces. Every input must end processed, salvaged or rejected
with a one-line reason naming it; the run never raises, and no other trace's outputs change.

CI tries a few inputs (derandomised, the same ones every time); ``make fuzz FUZZ_EXAMPLES=N``
tries N new ones. The count of inputs tried and their outcomes is printed at the end.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.core import tables
from pipeline.core.manifest import read_manifest
from pipeline.core.paths import DataPaths
from pipeline.wiring.run import Settings, process_traces, prune_vanished
from tests.data import processed
from tests.hostile import record_offsets, rewrite_trace

EXAMPLES = int(os.environ.get("SITCOST_FUZZ_EXAMPLES", "8"))
LONG_RUN = "SITCOST_FUZZ_EXAMPLES" in os.environ
TRIED: Counter[str] = Counter()
GOOD = 2  # good traces processed beside each fuzzed one


@pytest.fixture(scope="module")
def base(small_raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[DataPaths]:
    """A data root with GOOD processed traces; each example adds and then removes one file."""
    dp = processed(small_raw, tmp_path_factory.mktemp("fuzz") / "d", GOOD)
    yield dp
    total = sum(TRIED.values())
    print(
        f"\nfuzz: {total} inputs tried: " + ", ".join(f"{k} {v}" for k, v in sorted(TRIED.items()))
    )


def _outputs(dp: DataPaths, traces: list[str]) -> dict[str, bytes]:
    return {
        str(p.relative_to(dp.root)): p.read_bytes()
        for t in traces
        for p in sorted(dp.root.glob(f"*/trace={t}/part-0.parquet"))
    }


# ---------------------------------------------------------------- byte-level damage
@st.composite
def damaged(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` with one to three kinds of damage at drawn places."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["flip", "cut", "zero", "length", "insert", "delete"]))
        at = draw(st.integers(0, max(len(b) - 1, 0)))
        if kind == "flip":
            for _ in range(draw(st.integers(1, 16))):
                i = draw(st.integers(0, len(b) - 1))
                b[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            del b[at:]
        elif kind == "zero":
            n = draw(st.integers(1, 4096))
            b[at : at + n] = bytes(len(b[at : at + n]))
        elif kind == "length":  # a record's length field: small lies and huge ones
            recs = record_offsets(bytes(b))
            if recs:
                _, pos = draw(st.sampled_from(recs))
                claim = draw(
                    st.one_of(st.integers(0, 1 << 20), st.integers(1 << 20, (1 << 64) - 1))
                )
                if pos + 9 <= len(b):
                    b[pos + 1 : pos + 9] = struct.pack("<Q", claim)
        elif kind == "insert":
            b[at:at] = draw(st.binary(min_size=1, max_size=64))
        else:
            del b[at : at + draw(st.integers(1, 256))]
        if not b:
            break
    return bytes(b)


JSON = st.recursive(
    # integers as JSON writers emit them (64-bit); the writer cannot serialise larger ones
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=8,
)


def _check(dp: DataPaths, name: str, before: dict[str, bytes], good: list[str]) -> str:
    """The fuzzed trace's outcome after a run; fails on any broken promise."""
    m = read_manifest(dp, "ingest", "fuzz")
    assert m is not None, "every input gets an ingest verdict"
    assert m.status in ("ok", "partial", "rejected")
    if m.status == "rejected":
        reason = tables.read_partition("rejects", dp.rejects, "fuzz")["reason"][0]
        assert reason.startswith(f"raw/{name}: ") and "\n" not in reason, reason
        assert "Traceback" not in reason and len(reason) < 1000, reason
    else:
        row = tables.read_partition("traces", dp.traces, "fuzz").row(0, named=True)
        assert row["n_steps"] > 0 and row["partial"] == (m.status == "partial")
        vit = read_manifest(dp, "viterbi", "fuzz")
        assert vit is not None and vit.status in ("ok", "rejected", "skipped")
        trav = read_manifest(dp, "traversals", "fuzz")  # runs only after usable paths
        assert (trav is not None) == vit.usable
        assert trav is None or trav.status in ("ok", "rejected")
        if vit.status == "rejected":
            reason = tables.read_partition("rejects", dp.rejects, "fuzz")["reason"][0]
            assert reason.startswith(f"raw/{name}: ") and "\n" not in reason, reason
    assert _outputs(dp, good) == before, "another trace's outputs changed"
    return m.status


def _run_one(dp: DataPaths, content: bytes, kind: str) -> None:
    good = sorted(f.stem for f in dp.raw.glob("*.mcap"))
    before = _outputs(dp, good)
    f = dp.raw / "fuzz.mcap"
    f.write_bytes(content)
    try:
        process_traces(dp, sorted(dp.raw.glob("*.mcap")), Settings(), progress=False)
        TRIED[f"{kind} {_check(dp, f.name, before, good)}"] += 1
    finally:
        f.unlink(missing_ok=True)
        prune_vanished(dp)


FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=not LONG_RUN,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@FUZZ
@given(which=st.integers(0, GOOD - 1), data=st.data())
def test_damaged_bytes(base: DataPaths, which: int, data: st.DataObject) -> None:
    src = sorted(base.raw.glob("*.mcap"))[which]
    _run_one(base, data.draw(damaged(src.read_bytes())), "bytes")


@FUZZ
@given(
    which=st.integers(0, GOOD - 1),
    topic=st.sampled_from(
        ["/nav/belief", "/nav/action", "/nav/observation", "/nav/situation", "/truth/pose"]
    ),
    index=st.integers(0, 60),
    field=st.sampled_from(
        [
            "",
            "step",
            "states",
            "probs",
            "action",
            "left",
            "route",
            "commanded_speed_cm_s",
            "goal",
            "leg",
            "prior_arc",
            "cell",
            "state",
            "heading",
            "extra",
            "window",
        ]
    ),
    value=JSON,
)
def test_malformed_messages(
    base: DataPaths, tmp_path_factory: pytest.TempPathFactory, which: int, topic: str,
    index: int, field: str, value: Any,
) -> None:  # fmt: skip
    src = sorted(base.raw.glob("*.mcap"))[which]

    def mutate(t: str, i: int, msg: dict[str, Any]) -> object:
        if (t, i) != (topic, index):
            return msg
        return value if field == "" else msg | {field: value}

    out = tmp_path_factory.mktemp("msg") / "fuzz.mcap"
    rewrite_trace(src, out, message=mutate)
    _run_one(base, out.read_bytes(), "message")
