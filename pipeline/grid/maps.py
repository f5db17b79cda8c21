"""Grid maps for the stochastic grid testbed: procedural maps, the study's scaled maps, MovingAI files.

A map is a boolean array ``blocked`` of shape (H, W), row-major, ``True`` where the cell is
statically blocked. Cells are addressed as (row, col); outside the array counts as blocked.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.core import paths
from pipeline.core.errors import GridMapError, YamlError
from pipeline.core.yamlsafe import read_yaml

SCALED_MAPS = paths.SHARED_DATA / "movingai" / "scaled-maps.yaml"
MOVINGAI_MAPS = paths.SHARED_DATA / "movingai" / "maps"

# The study's 28 held-out test maps (spec: "Maps").
TEST_MAPS: tuple[str, ...] = (
    "sc1-TaleofTwoCities", "sc1-TheFrozenSea", "sc1-TheHighway", "sc1-TheatreofWar",
    "sc1-ThinIce", "sc1-Tribes", "sc1-Triskelion", "sc1-Turbo", "sc1-Typhoon", "sc1-ValleyofRe",
    "sc1-WarpGates", "sc1-WatersEdge", "sc1-WaypointJunction", "sc1-WheelofWar",
    "street-Shanghai_0", "street-Shanghai_1", "street-Shanghai_2", "street-Sydney_0",
    "street-Sydney_1", "street-Sydney_2", "wc3-riverrun", "wc3-scorchedbasin", "wc3-stromguarde",
    "wc3-swampofsorrows", "wc3-thecrucible", "wc3-theglaive", "wc3-timbermawhold",
    "wc3-tranquilpaths",
)  # fmt: skip

# The spec names . G free and @ O T W blocked; the benchmark's S (swamp, passable from regular
# terrain in the MovingAI format) appears in the wc3 maps and is read as free.
MOVINGAI_FREE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")


@dataclass(frozen=True, eq=False)
class GridMap:
    """A named static map: ``blocked`` is a read-only bool array (H, W)."""

    name: str
    blocked: NDArray[np.bool_]

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.blocked.shape[0]), int(self.blocked.shape[1]))

    @property
    def density(self) -> float:
        """Share of statically blocked cells."""
        return float(self.blocked.mean())


@dataclass(frozen=True)
class Scenario:
    """One line of a MovingAI ``.scen`` file; coordinates converted to (row, col)."""

    bucket: int
    map_file: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def grid_map(name: str, blocked: NDArray[np.bool_]) -> GridMap:
    """A GridMap owning a read-only C-contiguous copy of ``blocked``."""
    arr = np.array(blocked, dtype=np.bool_, order="C", copy=True)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise GridMapError(f"{name}: a map must be a non-empty 2-D grid, got shape {arr.shape}")
    arr.setflags(write=False)
    return GridMap(name, arr)


def procedural_map(height: int, width: int, density: float, seed: int) -> GridMap:
    """A random map: each cell blocked independently with probability ``density``.

    Drawn with numpy's Generator(PCG64(SeedSequence([seed, height, width]))), so the same
    arguments give the same map; named ``random-<H>x<W>-d<density>-s<seed>``.
    """
    if height < 1 or width < 1 or not 0.0 <= density < 1.0:
        raise GridMapError(
            f"procedural map: need height, width >= 1 and 0 <= density < 1, "
            f"got {height}x{width} density {density}"
        )
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, height, width])))
    blocked = rng.random((height, width)) < density
    return grid_map(f"random-{height}x{width}-d{density:g}-s{seed}", blocked)


def parse_rows(
    name: str, rows: Sequence[str], free: Iterable[str], blocked: Iterable[str]
) -> GridMap:
    """A GridMap from text rows; every row the same length, every character in ``free | blocked``."""
    free_set, blocked_set = frozenset(free), frozenset(blocked)
    if not rows:
        raise GridMapError(f"{name}: no map rows")
    width = len(rows[0])
    for i, row in enumerate(rows):
        if len(row) != width:
            raise GridMapError(f"{name}: row {i} has {len(row)} cells, row 0 has {width}")
        bad = set(row) - free_set - blocked_set
        if bad:
            raise GridMapError(f"{name}: row {i} has unknown cell characters {sorted(bad)}")
    codes = np.frombuffer("".join(rows).encode("utf-32-le"), dtype="<u4").reshape(len(rows), width)
    return grid_map(name, np.isin(codes, [ord(ch) for ch in sorted(blocked_set)]))


def load_scaled_maps(path: Path = SCALED_MAPS) -> dict[str, GridMap]:
    """Maps from a YAML mapping ``name -> rows of '.' (free) and '#' (blocked)``, in file order."""
    try:
        doc = read_yaml(path)
    except YamlError as exc:
        raise GridMapError(str(exc)) from exc
    if not isinstance(doc, dict) or not doc:
        raise GridMapError(f"{path}: expected a non-empty mapping from map name to rows")
    maps: dict[str, GridMap] = {}
    for name, text in doc.items():
        if not isinstance(text, str):
            raise GridMapError(f"{path}: map {name!r} is not a block of text rows")
        rows = [r.strip() for r in text.strip().splitlines()]
        maps[str(name)] = parse_rows(f"{path}: map {name}", rows, ".", "#")
    return {n: GridMap(n, m.blocked) for n, m in maps.items()}


def load_movingai_map(path: Path) -> GridMap:
    """A MovingAI ``.map`` file (header ``type``, ``height``, ``width``, ``map``, then rows).

    ``.``, ``G`` and ``S`` are free; ``@``, ``O``, ``T``, ``W`` blocked. Named after the file stem.
    """
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise GridMapError(f"{path}: cannot read MovingAI map ({exc})") from exc
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        elif parts:
            raise GridMapError(f"{path}: line {i + 1}: malformed header line {lines[i]!r}")
        i += 1
    if i == len(lines):
        raise GridMapError(f"{path}: no 'map' line, not a MovingAI map")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError) as exc:
        raise GridMapError(f"{path}: header needs integer 'height' and 'width'") from exc
    rows = [r.rstrip("\r\n") for r in lines[i + 1 : i + 1 + height]]
    if len(rows) != height:
        raise GridMapError(f"{path}: header says {height} rows, file has {len(rows)}")
    gm = parse_rows(str(path), rows, MOVINGAI_FREE, MOVINGAI_BLOCKED)
    if gm.shape[1] != width:
        raise GridMapError(f"{path}: header says width {width}, rows have {gm.shape[1]}")
    return GridMap(path.stem, gm.blocked)


def load_movingai_scen(path: Path) -> list[Scenario]:
    """The scenarios of a MovingAI ``.scen`` file (``version 1``; x = column, y = row)."""
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise GridMapError(f"{path}: cannot read MovingAI scenario file ({exc})") from exc
    if not lines or not lines[0].lower().startswith("version"):
        raise GridMapError(f"{path}: first line must be 'version 1', not a .scen file")
    out: list[Scenario] = []
    for n, line in enumerate(lines[1:], start=2):
        f = line.split("\t") if "\t" in line else line.split()
        if not f or not line.strip():
            continue
        if len(f) != 9:
            raise GridMapError(f"{path}: line {n}: expected 9 fields, got {len(f)}")
        try:
            b, w, h, sx, sy, gx, gy = (int(v) for v in (f[0], *f[2:8]))
            opt = float(f[8])
        except ValueError as exc:
            raise GridMapError(f"{path}: line {n}: non-numeric field ({exc})") from exc
        out.append(Scenario(b, f[1], w, h, (sy, sx), (gy, gx), opt))
    return out


def load_movingai_folder(folder: Path) -> dict[str, GridMap]:
    """Every ``*.map`` under ``folder`` (recursively), by file stem, in sorted path order."""
    if not folder.is_dir():
        raise GridMapError(f"{folder}: not a folder of MovingAI .map files")
    files = sorted(folder.rglob("*.map"))
    if not files:
        raise GridMapError(f"{folder}: no .map files found")
    maps: dict[str, GridMap] = {}
    for f in files:
        m = load_movingai_map(f)
        if m.name in maps:
            raise GridMapError(f"{f}: a second map named {m.name!r} in {folder}")
        maps[m.name] = m
    return maps


def parse_procedural_spec(spec: str) -> list[GridMap]:
    """Maps from ``random:<H>x<W>:<density>:<count>[:<first seed>]``, e.g. ``random:64x64:0.3:10``."""
    parts = spec.split(":")
    try:
        if parts[0] != "random" or len(parts) not in (4, 5):
            raise ValueError(spec)
        h, w = (int(v) for v in parts[1].lower().split("x"))
        density, count = float(parts[2]), int(parts[3])
        first = int(parts[4]) if len(parts) == 5 else 0
    except ValueError as exc:
        raise GridMapError(
            f"map spec {spec!r}: expected random:<H>x<W>:<density>:<count>[:<first seed>]"
        ) from exc
    return [procedural_map(h, w, density, first + i) for i in range(count)]


def select_maps(spec: str, maps_file: Path = SCALED_MAPS) -> list[GridMap]:
    """The maps a protocol runs on, from a spec.

    ``test``: the study's 28 test maps, ``train``: every other map of ``maps_file`` (the study's
    training maps), ``all``: every map of ``maps_file``; a comma-separated
    list of names in ``maps_file``; ``random:...`` (see ``parse_procedural_spec``); or the path
    of a folder of MovingAI ``.map`` files.
    """
    if spec.startswith("random:"):
        return parse_procedural_spec(spec)
    if spec not in ("test", "train", "all") and "," not in spec and Path(spec).is_dir():
        return list(load_movingai_folder(Path(spec)).values())
    available = load_scaled_maps(maps_file)
    if spec == "all":
        return list(available.values())
    if spec == "train":
        return [m for n, m in available.items() if n not in TEST_MAPS]
    names = list(TEST_MAPS) if spec == "test" else [s.strip() for s in spec.split(",") if s.strip()]
    missing = [n for n in names if n not in available]
    if missing:
        raise GridMapError(f"{maps_file}: no map named {', '.join(missing)}")
    return [available[n] for n in names]


def static_components(blocked: NDArray[np.bool_]) -> NDArray[np.int32]:
    """Labels (H, W) of 4-connected components of free cells, 1..n in scan order; 0 for blocked."""
    from scipy import ndimage

    labels, _ = ndimage.label(~blocked, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    return np.asarray(labels, dtype=np.int32)
