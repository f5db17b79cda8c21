"""A map-server occupancy map (YAML + PGM), read as nav2's map_server classifies its cells, and
what it says about a route graph: walls and openings beside each arc, edges through walls.

Work and memory are bounded before anything is allocated: the files' sizes and the image's cells
(ImportLimits), a resolution of 1 mm to 100 m per cell, and the map sampled no finer than
SAMPLE_M whatever its resolution.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core.errors import SiteFileError
from pipeline.model.site.graph import RouteGraph
from pipeline.model.site.limits import ImportLimits, finite, load_yaml, read_bounded, too_large
from pipeline.model.world import Node, arc_cells

SIDE_FROM_M, SIDE_TO_M = 0.25, 1.5  # a side is open if the map is free all this way out
SAMPLE_M = 0.025  # the map is sampled at half its resolution, but never finer than this
RESOLUTION_M = (1e-3, 100.0)  # metres per cell a map may have
MAX_HEADER_BYTES = 1 << 16  # a PGM header (with its comments) ends within this
_NOT_P2 = re.compile(rb"[^0-9 \t\r\n\v\f]")


@dataclass(frozen=True)
class SiteMap:
    """A map-server occupancy map. occ: (rows, cols) int8, 1 occupied, 0 free, -1 unknown;
    row 0 is the image's top row (the largest y)."""

    path: str
    image: str
    resolution: float  # m per cell
    origin: tuple[float, float, float]  # x, y (m), yaw (rad) of the lower-left cell's corner
    occ: np.ndarray = field(repr=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in cells."""
        return int(self.occ.shape[1]), int(self.occ.shape[0])

    def at_many(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Occupancy at points in the map frame (arrays of one shape): 1, 0, -1 (unknown or off
        the map), int8."""
        ox, oy, yaw = self.origin
        dx, dy = x - ox, y - oy
        c, s = math.cos(-yaw), math.sin(-yaw)
        col = np.floor((c * dx - s * dy) / self.resolution)
        row_up = np.floor((s * dx + c * dy) / self.resolution)
        h, w = self.occ.shape
        inside = (col >= 0) & (col < w) & (row_up >= 0) & (row_up < h)
        out = np.full(np.shape(x), -1, dtype=np.int8)
        out[inside] = self.occ[
            h - 1 - row_up[inside].astype(np.int64), col[inside].astype(np.int64)
        ]
        return out

    def at(self, x: float, y: float) -> int:
        """Occupancy at a point in the map frame: 1, 0, -1 (unknown or off the map)."""
        return int(self.at_many(np.array([x]), np.array([y]))[0])

    @property
    def step(self) -> float:
        """Spacing of the samples along a line (m): half a cell, at least SAMPLE_M."""
        return max(self.resolution / 2, SAMPLE_M)


def _header(data: bytes, path: Path) -> tuple[list[bytes], int]:
    """The PGM header's four tokens (magic, width, height, maxval) and where the pixels start."""
    head = data[:MAX_HEADER_BYTES]
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # '#' starts a comment
        while pos < len(head) and head[pos : pos + 1].isspace():
            pos += 1
        if head[pos : pos + 1] == b"#":
            pos = head.find(b"\n", pos) + 1 or len(head)
            continue
        start = pos
        while pos < len(head) and not head[pos : pos + 1].isspace() and pos - start < 16:
            pos += 1
        if start == pos or (pos >= len(head) and len(head) < len(data)):
            raise SiteFileError(f"{path}: truncated or overlong PGM header")
        tokens.append(head[start:pos])
    return tokens, pos


def _p2_pixels(body: memoryview, n: int, maxval: int, path: Path) -> np.ndarray:
    """The first n whitespace-separated decimal pixels of a P2 body (at most maxval), read a
    chunk at a time into the image's own dtype."""
    bad = _NOT_P2.search(body)
    if bad is not None:
        raise SiteFileError(
            f"{path}: a P2 pixel is not a number ({bad.group()!r} at byte {bad.start()} of the pixels)"
        )
    out = np.zeros(n, dtype=np.uint8 if maxval < 256 else np.uint16)
    got, pos, chunk = 0, 0, 1 << 20
    while got < n and pos < len(body):
        end = min(pos + chunk, len(body))
        while end < len(body) and body[end] not in b" \t\r\n\v\f":
            end += 1  # cut between two numbers
        tokens = bytes(body[pos:end]).split()[: n - got]
        if any(len(t) > 6 for t in tokens):
            raise SiteFileError(f"{path}: a P2 pixel has more than 6 digits")
        vals = np.fromiter(map(int, tokens), np.int64, len(tokens))
        if len(vals) and int(vals.max()) > maxval:
            raise SiteFileError(f"{path}: a PGM pixel exceeds maxval {maxval}")
        out[got : got + len(vals)] = vals
        got, pos = got + len(vals), end
    if got < n:
        raise SiteFileError(f"{path}: PGM pixels truncated ({got} of {n})")
    return out


def read_pgm(path: Path, limits: ImportLimits | None = None) -> np.ndarray:
    """A PGM image (P5 binary or P2 text) as a (rows, cols) array of values 0..maxval (uint8 for
    maxval < 256, else uint16)."""
    limits = limits or ImportLimits()
    data = read_bounded(path, "map image", "max_map_bytes", limits)
    tokens, pos = _header(data, path)
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise SiteFileError(f"{path}: not a PGM image (magic {magic[:2]!r}); only PGM is read")
    try:
        w, h, maxval = (int(t) for t in tokens[1:])
    except ValueError as exc:
        raise SiteFileError(f"{path}: bad PGM header {tokens[1:]!r}") from exc
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise SiteFileError(f"{path}: bad PGM size {w} x {h} or maxval {maxval}")
    if w * h > limits.max_map_cells:
        fact = f"the map image is {w} x {h} cells"
        raise too_large(path, fact, "max_map_cells", limits.max_map_cells)
    dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(np.uint16)
    if magic == b"P2":
        return _p2_pixels(memoryview(data)[pos:], w * h, maxval, path).reshape(h, w)
    body = memoryview(data)[pos + 1 :]
    raw_dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
    if len(body) < w * h * raw_dtype.itemsize:
        got = len(body) // raw_dtype.itemsize
        raise SiteFileError(f"{path}: PGM pixels truncated ({got} of {w * h})")
    vals = np.frombuffer(body, dtype=raw_dtype, count=w * h).astype(dtype, copy=False)
    if int(vals.max()) > maxval:
        raise SiteFileError(f"{path}: a PGM pixel exceeds maxval {maxval}")
    return vals.reshape(h, w)


def _number(raw: Any, key: str, path: Path) -> float:
    """A finite number, as yaml-cpp reads one (PyYAML takes 1e-9, without a dot, as text)."""
    v = raw[key]
    x = finite(v)
    if x is None:
        raise SiteFileError(f"{path}: {key} {str(v)[:40]!r} is not a finite number")
    return x


def read_map(path: Path, limits: ImportLimits | None = None) -> SiteMap:
    """Read a map-server map (YAML + PGM) as nav2's map_server classifies its cells.

    p = (m - v) / m (v / m with ``negate: 1``), m = the image's largest pixel, at least 255;
    occupied if p > occupied_thresh, free if p < free_thresh, else unknown (modes trinary and
    scale alike: occupancy only).
    """
    path = Path(path)
    raw = load_yaml(path, "map YAML")
    if not isinstance(raw, dict):
        raise SiteFileError(f"{path}: a map YAML must be a mapping")
    for key in ("image", "resolution", "origin"):
        if key not in raw:
            raise SiteFileError(f"{path}: no {key}")
    mode = str(raw.get("mode", "trinary"))
    if mode not in ("trinary", "scale"):
        raise SiteFileError(f"{path}: map mode {mode[:20]!r} not read (trinary or scale)")
    raw.setdefault("negate", 0)
    raw.setdefault("occupied_thresh", 0.65)
    raw.setdefault("free_thresh", 0.25)
    res = _number(raw, "resolution", path)
    lo, hi = RESOLUTION_M
    if not lo <= res <= hi:
        raise SiteFileError(f"{path}: resolution {res:.6g} m per cell is outside {lo:g} to {hi:g}")
    origin = raw["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise SiteFileError(f"{path}: origin must be [x, y, yaw]")
    ox, oy, oyaw = (_number({"origin": v}, "origin", path) for v in origin)
    occ_t, free_t = _number(raw, "occupied_thresh", path), _number(raw, "free_thresh", path)
    negate = raw["negate"]
    if isinstance(negate, bool) or negate not in (0, 1) or not 0 <= free_t <= occ_t <= 1:
        raise SiteFileError(
            f"{path}: negate must be 0 or 1, 0 <= free_thresh <= occupied_thresh <= 1"
        )
    image = str(raw["image"])
    pix = read_pgm(path.parent / image, limits)
    maxval = max(int(pix.max()), 1)
    if maxval <= 255:
        maxval = 255
    v = np.arange(int(pix.max()) + 1)
    p = v / maxval if negate else (maxval - v) / maxval
    table = np.where(p > occ_t, 1, np.where(p < free_t, 0, -1)).astype(np.int8)
    return SiteMap(str(path), image, res, (ox, oy, oyaw), table[pix])


def arc_sides(site_map: SiteMap, u: Node, v: Node) -> tuple[str, str]:
    """What a sonar sees left and right of each interior cell of the arc u -> v on the map:
    "o" if every point SIDE_FROM_M to SIDE_TO_M out square to the arc is free, else "w"."""
    cells = np.array(arc_cells(u, v), dtype=np.float64).reshape(-1, 2)
    length = math.hypot(v.x - u.x, v.y - u.y)
    nx, ny = -(v.y - u.y) / length, (v.x - u.x) / length  # unit normal to the left
    step = site_map.step
    reach = SIDE_FROM_M + step * np.arange(int((SIDE_TO_M - SIDE_FROM_M) / step) + 1)
    out = []
    for sign in (1.0, -1.0):
        px = cells[:, :1] + sign * nx * reach[None, :]
        py = cells[:, 1:] + sign * ny * reach[None, :]
        free = (site_map.at_many(px, py) == 0).all(axis=1)
        out.append("".join("o" if f else "w" for f in free.tolist()))
    return out[0], out[1]


def map_warnings(graph: RouteGraph, site_map: SiteMap) -> list[str]:
    """Nodes and edges that are not in free space on the map, one line each."""
    out = []
    name = site_map.image
    for n in sorted(graph.nodes.values(), key=lambda n: n.id):
        at = site_map.at(n.x, n.y)
        if at != 0:
            what = "an occupied" if at == 1 else "an unknown (or off-map)"
            out.append(f"{graph.path}: node {n.id} lies in {what} cell of {name}")
    seen: set[tuple[int, int]] = set()
    for e in graph.edges:
        key = (min(e.start, e.end), max(e.start, e.end))
        if key in seen or e.start == e.end:
            continue
        seen.add(key)
        a, b = graph.nodes[e.start], graph.nodes[e.end]
        length = math.hypot(b.x - a.x, b.y - a.y)
        k = max(2, math.ceil(length / site_map.step))
        i = np.arange(k + 1)
        xs, ys = a.x + (b.x - a.x) * i / k, a.y + (b.y - a.y) * i / k
        bad = int((site_map.at_many(xs, ys) == 1).sum())
        if bad:
            out.append(
                f"{graph.path}: edge {e.id} ({e.start}-{e.end}) crosses "
                f"{bad * length / (k + 1):.2f} m of occupied cells of {name}"
            )
    return out
