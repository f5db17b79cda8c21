"""World specs: the planner's topological map, its metric data and the dynamics of obstacles.

A world file (YAML, in ``datasets/worlds/``) holds nodes with coordinates in metres, arcs between
them, the rules that slow the robot in some areas at some times, the number of random obstacles
per run, and the tasks the robot runs. A hand-written world keeps to a grid: integer coordinates
and axis-aligned arcs, which catches typos. A world imported from a site's files (it has a
``site`` section, see pipeline/model/site/) has float coordinates, arcs at any angle, one-way
arcs, and keeps the nav2_route node and edge ids it came from: each arc lists the edges that run
along it (``forward`` u -> v, ``reverse`` v -> u); an edge that passes through nodes on its way is
listed on every arc of its way and its way is in ``chains``; an edge the world has no arc for (a
self-loop) is in ``site.set_aside``.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import orjson

from pipeline.core import paths
from pipeline.core.errors import WorldSpecError, YamlError
from pipeline.core.yamlsafe import load_yaml
from pipeline.model.clock import DEFAULT_ZONE, TimeZoneError, zone

ARC_TYPES = ("corridor", "door", "lobby", "room")
MIN_ARC_M = 1e-3  # an imported arc shorter than this is a zero-length edge
MIN_ANGLE_DEG = 1e-6  # arcs leaving a node in one direction would share their heading
MAX_SITE_CELLS = 50_000  # a site world's POMDP cells unless its spec's site.limits raise it
DAYS = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")


@dataclass(frozen=True)
class Node:
    id: str
    x: float  # metres (an int in a hand-written world)
    y: float
    kind: str
    nav2_id: int = -1  # the nav2_route node id of an imported world, -1 otherwise
    aliases: tuple[int, ...] = ()  # nav2 node ids at the very same place, merged into this one


@dataclass(frozen=True)
class Arc:
    id: int
    u: str
    v: str
    type: str
    corridor: str
    length: float  # metres, from the node coordinates (an int in a hand-written world)
    blockage: float = 0.0  # probability that the arc cannot be traversed (e.g. a closed door)
    recovery_s: float = 0.0  # expected seconds to recover when it is found blocked
    # nav2_route edge ids of an imported world, u -> v and v -> u (none: a one-way arc)
    forward: tuple[int, ...] = ()
    reverse: tuple[int, ...] = ()
    # what a sonar sees left and right of each interior cell (u -> v order, facing v): "o" open
    # space, "w" a wall; "" = walls all along (a site's map gives them, see site.py)
    left: str = ""
    right: str = ""

    @property
    def oneway(self) -> bool:
        """Only u -> v may be planned (the robot can still be pushed back): a site's arc with no
        reverse edge."""
        return bool(self.forward) and not self.reverse


@dataclass(frozen=True)
class Chain:
    """A nav2 edge that passes straight through nodes on its way: the arcs it runs along."""

    edge: int
    path: tuple[str, ...]  # node names from its start node to its end node
    arcs: tuple[int, ...]  # the arc between each two nodes of the path, in order


@dataclass(frozen=True)
class SetAside:
    """A nav2 edge the world has no arc for: a self-loop, or its two nodes at one place."""

    edge: int
    start: int  # nav2 node ids, as in the graph
    end: int
    reason: str


@dataclass(frozen=True)
class Site:
    """Where an imported world came from: its nav2_route graph, the frame and the map, and what
    the import changed in the graph's shape."""

    graph: str  # file name of the GeoJSON route graph
    frame: str = "map"  # frame of the node coordinates
    map_image: str = ""  # the map-server map's image file name, "" without a map
    map_resolution: float = 0.0  # metres per map cell
    map_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y (m), yaw (rad) of cell (0, 0)
    map_size: tuple[int, int] = (0, 0)  # width, height in map cells
    set_aside: tuple[SetAside, ...] = ()
    # an edge's own nav2 start and end ids where one is an alias of its arc's node
    alias_ends: dict[int, tuple[int, int]] = field(default_factory=dict)
    changes: tuple[str, ...] = ()  # one line each: what the import changed and why
    max_cells: int = MAX_SITE_CELLS


@dataclass(frozen=True)
class Area:
    """A set of arcs named by type, by corridor, or by id (the union of what is given)."""

    types: tuple[str, ...] = ()
    corridors: tuple[str, ...] = ()
    arcs: tuple[int, ...] = ()

    def contains(self, arc: Arc) -> bool:
        return arc.type in self.types or arc.corridor in self.corridors or arc.id in self.arcs


@dataclass(frozen=True)
class Rule:
    """While active, the robot needs ``slowdown`` times as long per metre in ``area``.

    Active on ``days`` (0 = Monday) from ``start_s`` to ``end_s`` seconds since midnight.
    """

    name: str
    area: Area
    days: tuple[int, ...]
    start_s: int
    end_s: int
    slowdown: float

    def active(self, t: datetime) -> bool:
        sec = t.hour * 3600 + t.minute * 60 + t.second
        return t.weekday() in self.days and self.start_s <= sec < self.end_s


@dataclass(frozen=True)
class RandomObstacles:
    """``count`` arcs drawn per run (outside ``exclude``) get a slowdown drawn from the range."""

    count: int
    slowdown: tuple[float, float]
    exclude: Area


@dataclass(frozen=True)
class TaskRule:
    """Runs that start on ``days`` between ``start_s`` and ``end_s`` (local, seconds since
    midnight) draw their goals from ``stops`` instead (a site's work of those hours)."""

    name: str
    days: tuple[int, ...]
    start_s: int
    end_s: int
    stops: tuple[str, ...]

    def active(self, t: datetime) -> bool:
        sec = t.hour * 3600 + t.minute * 60 + t.second
        return t.weekday() in self.days and self.start_s <= sec < self.end_s


@dataclass(frozen=True)
class Tasks:
    """What the robot is asked to do: a fixed tour of stops, or random legs between goals
    (from the first rule of ``when`` that holds at the run's start, else from ``stops``)."""

    kind: str  # "tour" | "random"
    stops: tuple[str, ...]
    legs: tuple[int, int] = (1, 1)
    when: tuple[TaskRule, ...] = ()
    starts: tuple[str, ...] = ()  # where random runs start (e.g. the chargers); () = any stop

    def stops_at(self, t: datetime) -> tuple[str, ...]:
        """The stops a run starting at local time t draws its goals from."""
        return next((r.stops for r in self.when if r.active(t)), self.stops)


@dataclass(frozen=True)
class Noise:
    """The navigation module's model of its sensors and dead reckoning (also the simulator's)."""

    sensor_false: float  # probability that one sonar feature is misread
    advance: tuple[float, float, float]  # P(advance 0, 1, 2 cells | forward)
    turn_fail: float  # probability that a turn leaves the heading unchanged

    def scaled(self, factor: float) -> Noise:
        """The same model with false readings and dead-reckoning error multiplied by factor."""
        p0, _, p2 = self.advance
        p0, p2 = min(p0 * factor, 0.45), min(p2 * factor, 0.45)
        return Noise(
            sensor_false=min(self.sensor_false * factor, 0.5),
            advance=(p0, 1.0 - p0 - p2, p2),
            turn_fail=min(self.turn_fail * factor, 0.5),
        )


@dataclass(frozen=True)
class Robot:
    speed_cm_s: tuple[float, float]  # commanded speed range, drawn per run
    turn_s: float  # seconds per 90 degree turn
    stop_s: float  # seconds per stop step


@dataclass(frozen=True, eq=False)
class World:
    name: str
    description: str
    nodes: dict[str, Node]
    arcs: dict[int, Arc]
    schedule: tuple[Rule, ...]
    random_obstacles: RandomObstacles
    tasks: Tasks
    noise: Noise
    robot: Robot
    hash: str = field(compare=False)
    source: str = field(compare=False, repr=False)  # the spec text, attached to every trace
    # the site's IANA time zone: schedules are in its local time; logs carry UTC
    timezone: str = field(default=DEFAULT_ZONE, compare=False)
    site: Site | None = field(default=None, compare=False)  # set for worlds imported from a site
    # an imported world's nav2 edges that pass through nodes, by edge id
    chains: dict[int, Chain] = field(default_factory=dict, compare=False)

    def arcs_of(self, node: str) -> list[Arc]:
        return [a for a in self.arcs.values() if node in (a.u, a.v)]


def _hhmm(text: object, where: str) -> int:
    if isinstance(text, int):  # YAML reads an unquoted 10:30 as the sexagesimal 630
        raise WorldSpecError(f'{where}: time {text!r} is a number; quote times as "HH:MM"')
    try:
        h, m = (int(p) for p in str(text).split(":"))
    except ValueError as exc:
        raise WorldSpecError(f"{where}: time {text!r} is not HH:MM") from exc
    sec = h * 3600 + m * 60
    if not (0 <= m < 60 and 0 <= h <= 24 and sec <= 86400):
        raise WorldSpecError(f"{where}: time {text!r} out of 00:00-24:00")
    return sec


def _area(raw: Any, where: str) -> Area:
    if not isinstance(raw, dict):
        raise WorldSpecError(f"{where}: area must be a mapping of type/corridor/arcs")
    unknown = set(raw) - {"type", "corridor", "arcs"}
    if unknown:
        raise WorldSpecError(f"{where}: unknown area keys {sorted(unknown)}")

    def many(key: str) -> tuple[Any, ...]:
        v = raw.get(key, [])
        return tuple(v) if isinstance(v, list) else (v,)

    return Area(
        types=tuple(str(t) for t in many("type")),
        corridors=tuple(str(c) for c in many("corridor")),
        arcs=tuple(int(a) for a in many("arcs")),
    )


def _task_rules(raw: Any, where: str) -> tuple[TaskRule, ...]:
    if not isinstance(raw, list):
        raise WorldSpecError(f"{where}: must be a list of {{name, days, from, to, stops}}")
    out = []
    for i, r in enumerate(raw):
        w = f"{where}[{i}]"
        if not isinstance(r, dict) or set(r) - {"name", "days", "from", "to", "stops"}:
            raise WorldSpecError(f"{w}: must be a mapping of name, days, from, to, stops")
        start, end = _hhmm(r.get("from", "00:00"), w), _hhmm(r.get("to", "24:00"), w)
        if start >= end:
            raise WorldSpecError(f"{w}: from {r.get('from')} is not before to {r.get('to')}")
        stops = r.get("stops")
        if not isinstance(stops, list) or len(stops) < 2:
            raise WorldSpecError(f"{w}: stops must be a list of at least two nodes")
        days = _days(r.get("days"), w)
        out.append(TaskRule(str(r.get("name", f"tasks{i}")), days, start, end,
                            tuple(str(s) for s in stops)))  # fmt: skip
    return tuple(out)


def _days(raw: Any, where: str) -> tuple[int, ...]:
    if raw in (None, "all"):
        return tuple(range(7))
    if raw == "weekdays":
        return (0, 1, 2, 3, 4)
    if raw == "weekend":
        return (5, 6)
    try:
        return tuple(sorted(DAYS.index(str(d).lower()[:3]) for d in raw))
    except (ValueError, TypeError) as exc:
        raise WorldSpecError(f"{where}: days {raw!r} not a list of mon..sun") from exc


def parse_world(text: str, origin: str = "<world>") -> World:
    """Parse and validate a world spec from its YAML text; ``origin`` names it in errors."""
    try:
        raw = load_yaml(text, origin)
    except YamlError as exc:
        raise WorldSpecError(str(exc)) from exc
    if not isinstance(raw, dict):
        raise WorldSpecError(f"{origin}: top level must be a mapping")
    try:
        return _build(raw, text, origin)
    except KeyError as exc:
        raise WorldSpecError(f"{origin}: missing key {exc}") from exc
    except (ValueError, TypeError) as exc:
        raise WorldSpecError(f"{origin}: bad value ({exc})") from exc


def _metres(v: object, where: str) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise WorldSpecError(f"{where}: coordinate {v!r} is not a whole number of metres")
    return v


def _float_metres(v: object, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise WorldSpecError(f"{where}: coordinate {v!r} is not a number of metres")
    return v


def _site(raw: Any, origin: str) -> Site:
    if not isinstance(raw, dict):
        raise WorldSpecError(f"{origin}: site must be a mapping")
    m = raw.get("map", {}) or {}
    ox, oy, oyaw = (float(v) for v in m.get("origin", [0.0, 0.0, 0.0]))
    w, h = (int(v) for v in m.get("size", [0, 0]))
    set_aside = tuple(
        SetAside(int(e["edge"]), int(e["from"]), int(e["to"]), str(e.get("reason", "")))
        for e in raw.get("set_aside", []) or []
    )
    limits = raw.get("limits", {}) or {}
    alias_ends = {
        int(e["edge"]): (int(e["from"]), int(e["to"])) for e in raw.get("alias_ends", []) or []
    }
    return Site(
        graph=str(raw["graph"]),
        frame=str(raw.get("frame", "map")),
        map_image=str(m.get("image", "")),
        map_resolution=float(m.get("resolution", 0.0)),
        map_origin=(ox, oy, oyaw),
        map_size=(w, h),
        set_aside=set_aside,
        alias_ends=alias_ends,
        changes=tuple(str(c) for c in raw.get("changes", []) or []),
        max_cells=int(limits.get("max_cells", MAX_SITE_CELLS)),
    )


def _chains(
    raw: Any, nodes: dict[str, Node], arcs: dict[int, Arc], origin: str
) -> dict[int, Chain]:
    """The ``chains`` of a site world, each checked against the arcs that list its edge."""
    between = {frozenset((a.u, a.v)): a for a in arcs.values()}
    out: dict[int, Chain] = {}
    for c in raw or []:
        eid, path = int(c["edge"]), tuple(str(n) for n in c["path"])
        where = f"{origin}: chain of edge {eid}"
        if eid in out:
            raise WorldSpecError(f"{where} given twice")
        if len(path) < 3 or len(set(path)) != len(path) or set(path) - set(nodes):
            raise WorldSpecError(f"{where}: path must be 3 or more distinct nodes")
        way = []
        for a, b in itertools.pairwise(path):
            arc = between.get(frozenset((a, b)))
            if arc is None:
                raise WorldSpecError(f"{where}: no arc between {a} and {b}")
            if eid not in (arc.forward if (arc.u, arc.v) == (a, b) else arc.reverse):
                raise WorldSpecError(f"{where}: arc {arc.id} does not list it from {a} to {b}")
            way.append(arc.id)
        out[eid] = Chain(eid, path, tuple(way))
    return out


def _check_cell_count(arcs: dict[int, Arc], n_nodes: int, site: Site, origin: str) -> None:
    """A site world's POMDP cells are bounded before it is compiled."""
    cells = n_nodes + sum(segments(a.length) - 1 for a in arcs.values())
    if cells > site.max_cells:
        raise WorldSpecError(
            f"{origin}: {cells} POMDP cells (about one per metre of arc), over site.limits"
            f" max_cells = {site.max_cells}"
        )


def _build(raw: dict[str, Any], text: str, origin: str) -> World:
    site = _site(raw["site"], origin) if "site" in raw else None
    coord = _metres if site is None else _float_metres
    nodes: dict[str, Node] = {}
    for n in raw["nodes"]:
        where = f"{origin}: node {n.get('id')}"
        node = Node(
            str(n["id"]),
            coord(n["x"], where),
            coord(n["y"], where),
            str(n.get("kind", "junction")),
            int(n.get("nav2", -1)),
            tuple(int(i) for i in n.get("aliases", [])),
        )
        if node.id in nodes:
            raise WorldSpecError(f"{origin}: node {node.id} defined twice")
        nodes[node.id] = node
    arcs: dict[int, Arc] = {}
    pairs: set[frozenset[str]] = set()
    for a in raw["arcs"]:
        aid, u, v = int(a["id"]), str(a["from"]), str(a["to"])
        where = f"{origin}: arc {aid}"
        if aid in arcs:
            raise WorldSpecError(f"{where} defined twice")
        if u not in nodes or v not in nodes:
            raise WorldSpecError(f"{where} joins unknown node {u if u not in nodes else v}")
        if frozenset((u, v)) in pairs:
            raise WorldSpecError(f"{where}: a second arc between {u} and {v}")
        pairs.add(frozenset((u, v)))
        nu, nv = nodes[u], nodes[v]
        length: float
        if site is None:
            if nu.x != nv.x and nu.y != nv.y:
                raise WorldSpecError(f"{where} ({u}-{v}) is not axis-aligned")
            length = abs(nu.x - nv.x) + abs(nu.y - nv.y)
            if length < 1:
                raise WorldSpecError(f"{where} has zero length")
        else:
            length = math.hypot(nv.x - nu.x, nv.y - nu.y)
            if length < MIN_ARC_M:
                raise WorldSpecError(f"{where} has zero length")
            if not length <= site.max_cells:
                raise WorldSpecError(f"{where}: {length:.6g} m long, over site.limits max_cells")
        typ = str(a.get("type", "corridor"))
        if typ not in ARC_TYPES:
            raise WorldSpecError(f"{where}: type {typ!r} not one of {ARC_TYPES}")
        blockage, recovery = float(a.get("blockage", 0.0)), float(a.get("recovery_s", 0.0))
        if not (0.0 <= blockage <= 1.0 and recovery >= 0.0):
            raise WorldSpecError(f"{where}: blockage must be in [0, 1] and recovery_s >= 0")
        fwd = tuple(int(e) for e in a.get("forward", []))
        rev = tuple(int(e) for e in a.get("reverse", []))
        if site is not None and not fwd:
            raise WorldSpecError(f"{where}: no forward nav2 edge ids")
        sides = [str(a.get(k, "")) for k in ("left", "right")]
        n_inner = segments(length) - 1
        for k, side in zip(("left", "right"), sides, strict=True):
            if side and (len(side) != n_inner or set(side) - {"o", "w"}):
                raise WorldSpecError(f"{where}: {k} must be {n_inner} letters o or w")
        arcs[aid] = Arc(
            aid, u, v, typ, str(a.get("corridor", "")), length, blockage, recovery, fwd, rev, *sides
        )
    chains: dict[int, Chain] = {}
    if site is None:
        _check_cells(nodes, arcs, origin)
    else:
        _check_cell_count(arcs, len(nodes), site, origin)
        _check_directions(nodes, arcs, origin)
        chains = _chains(raw.get("chains"), nodes, arcs, origin)
        _check_nav2_ids(nodes, arcs, chains, site, origin)

    schedule = []
    for i, r in enumerate(raw.get("schedule", []) or []):
        where = f"{origin}: schedule[{i}]"
        start, end = _hhmm(r.get("from", "00:00"), where), _hhmm(r.get("to", "24:00"), where)
        if start >= end:
            raise WorldSpecError(f"{where}: from {r.get('from')} is not before to {r.get('to')}")
        slow = float(r["slowdown"])
        if slow < 1.0:
            raise WorldSpecError(f"{where}: slowdown {slow} < 1")
        schedule.append(
            Rule(
                str(r.get("name", f"rule{i}")),
                _area(r["area"], where),
                _days(r.get("days"), where),
                start,
                end,
                slow,
            )
        )
    ro = raw.get("random_obstacles", {}) or {}
    lo, hi = ro.get("slowdown", [2.0, 4.0])
    random_obstacles = RandomObstacles(
        int(ro.get("count", 0)),
        (float(lo), float(hi)),
        _area(ro.get("exclude", {}), f"{origin}: random_obstacles"),
    )
    t = raw["tasks"]
    tasks = Tasks(
        str(t["kind"]),
        tuple(str(s) for s in t["stops"]),
        tuple(t.get("legs", [1, 1])),
        _task_rules(t.get("when", []) or [], f"{origin}: tasks.when"),
        tuple(str(s) for s in t.get("starts", []) or []),
    )
    if tasks.kind not in ("tour", "random"):
        raise WorldSpecError(f"{origin}: tasks.kind must be tour or random")
    if (tasks.when or tasks.starts) and tasks.kind != "random":
        raise WorldSpecError(f"{origin}: tasks.when and tasks.starts need tasks.kind random")
    for area, where in [(r.area, f"schedule rule {r.name!r}") for r in schedule] + [
        (random_obstacles.exclude, "random_obstacles.exclude")
    ]:
        _check_area(area, arcs, f"{origin}: {where}")
    for s in tasks.stops + tasks.starts + tuple(s for r in tasks.when for s in r.stops):
        if s not in nodes:
            raise WorldSpecError(f"{origin}: task stop {s} is not a node")
    nz = raw.get("noise", {}) or {}
    adv = tuple(float(p) for p in nz.get("advance", [0.1, 0.8, 0.1]))
    if len(adv) != 3 or abs(sum(adv) - 1.0) > 1e-9:
        raise WorldSpecError(f"{origin}: noise.advance must be 3 probabilities summing to 1")
    noise = Noise(float(nz.get("sensor_false", 0.05)), adv, float(nz.get("turn_fail", 0.05)))
    rb = raw.get("robot", {}) or {}
    speed = rb.get("speed_cm_s", [30.0, 40.0])
    robot = Robot(
        (float(speed[0]), float(speed[1])),
        float(rb.get("turn_s", 3.0)),
        float(rb.get("stop_s", 1.0)),
    )
    tz = str(raw.get("timezone", DEFAULT_ZONE))
    try:
        zone(tz)
    except TimeZoneError as exc:
        raise WorldSpecError(f"{origin}: {exc}") from exc
    canon = orjson.dumps(raw, option=orjson.OPT_SORT_KEYS)
    return World(
        name=str(raw["name"]),
        description=str(raw.get("description", "")),
        nodes=nodes,
        arcs=arcs,
        schedule=tuple(schedule),
        random_obstacles=random_obstacles,
        tasks=tasks,
        noise=noise,
        robot=robot,
        hash=hashlib.sha256(canon).hexdigest()[:16],
        source=text,
        timezone=tz,
        site=site,
        chains=chains,
    )


def _check_area(area: Area, arcs: dict[int, Arc], where: str) -> None:
    """Every type, corridor and arc an area names must exist: a typo would match nothing."""
    corridors = {a.corridor for a in arcs.values()}
    for t in area.types:
        if t not in ARC_TYPES:
            raise WorldSpecError(f"{where}: unknown arc type {t!r}")
    for c in area.corridors:
        if c not in corridors:
            raise WorldSpecError(f"{where}: no arc is in corridor {c!r}")
    for a in area.arcs:
        if a not in arcs:
            raise WorldSpecError(f"{where}: unknown arc {a}")


def _check_cells(nodes: dict[str, Node], arcs: dict[int, Arc], origin: str) -> None:
    """Arcs may meet only at nodes: no interior cell may coincide with another cell."""
    owner: dict[tuple[float, float], str] = {(n.x, n.y): f"node {n.id}" for n in nodes.values()}
    if len(owner) != len(nodes):
        raise WorldSpecError(f"{origin}: two nodes share a coordinate")
    for arc in arcs.values():
        for xy in interior_cells(nodes[arc.u], nodes[arc.v]):
            if xy in owner:
                raise WorldSpecError(
                    f"{origin}: arc {arc.id} crosses {owner[xy]} at {xy} without a node"
                )
            owner[xy] = f"arc {arc.id}"


def _check_directions(nodes: dict[str, Node], arcs: dict[int, Arc], origin: str) -> None:
    """Arcs leaving a node must differ in direction (by MIN_ANGLE_DEG): a heading per arc."""
    out: dict[str, list[tuple[float, int]]] = {}
    for arc in arcs.values():
        for a, b in ((nodes[arc.u], nodes[arc.v]), (nodes[arc.v], nodes[arc.u])):
            deg = math.degrees(math.atan2(b.y - a.y, b.x - a.x)) % 360.0
            out.setdefault(a.id, []).append((deg, arc.id))
    for nid, dirs in out.items():
        dirs.sort()
        for (d1, a1), (d2, a2) in itertools.pairwise([*dirs, (dirs[0][0] + 360.0, dirs[0][1])]):
            if len(dirs) > 1 and d2 - d1 < MIN_ANGLE_DEG:
                raise WorldSpecError(
                    f"{origin}: arcs {a1} and {a2} leave node {nid} in the same direction"
                )


def _check_nav2_ids(
    nodes: dict[str, Node],
    arcs: dict[int, Arc],
    chains: dict[int, Chain],
    site: Site,
    origin: str,
) -> None:
    """A site's nav2 ids, of nodes (and aliases) and edges together, are unique: they go back.
    A chain's edge is listed on the arcs of its way alone."""
    owner: dict[int, str] = {}
    named = [(i, f"node {n.id}") for n in nodes.values() for i in (n.nav2_id, *n.aliases)]
    named += [
        (e, f"arc {a.id}")
        for a in arcs.values()
        for e in (*a.forward, *a.reverse)
        if e not in chains or a.id == chains[e].arcs[0]
    ]
    named += [(e.edge, "a set-aside edge") for e in site.set_aside]
    place = {i: n.id for n in nodes.values() for i in (n.nav2_id, *n.aliases)}
    for eid, ends in site.alias_ends.items():
        if any(i not in place for i in ends):
            raise WorldSpecError(f"{origin}: alias_ends of edge {eid} name a node not in the world")
    listing: dict[int, list[int]] = {}
    for a in arcs.values():
        for e in {*a.forward, *a.reverse} & chains.keys():
            listing.setdefault(e, []).append(a.id)
    for c in chains.values():
        listed = sorted(listing.get(c.edge, []))
        if listed != sorted(c.arcs):
            raise WorldSpecError(
                f"{origin}: edge {c.edge} is listed on arcs {listed}, its chain runs along"
                f" {sorted(c.arcs)}"
            )
    for i, who in named:
        if i < 0:
            raise WorldSpecError(f"{origin}: {who} has no nav2 id")
        if i in owner:
            raise WorldSpecError(f"{origin}: nav2 id {i} of {who} is also {owner[i]}'s")
        owner[i] = who


def segments(length_m: float) -> int:
    """Steps along an arc of that length: the nearest whole number of metres, at least one."""
    return max(1, round(length_m))


def arc_cells(a: Node, b: Node) -> list[tuple[float, float]]:
    """The cells strictly between two nodes, evenly spaced about 1 m apart, from a to b.

    An arc of L metres has segments(L) steps of L / segments(L) m (0.75 to 1.5 m; an arc under
    1.5 m, even of 0.4 m, is a single step from node to node).
    """
    n = segments(math.hypot(b.x - a.x, b.y - a.y))
    return [(a.x + (b.x - a.x) * i / n, a.y + (b.y - a.y) * i / n) for i in range(1, n)]


def interior_cells(a: Node, b: Node) -> list[tuple[int, int]]:
    """The 1 m cells strictly between two nodes of an axis-aligned arc on the grid, from a to b."""
    return [(int(x), int(y)) for x, y in arc_cells(a, b)]


_LOADED: dict[tuple[str, str], World] = {}


def load_world(name_or_path: str | Path) -> World:
    """Load a world by name (from datasets/worlds/) or by path; parsed once per file text
    (YAML parsing costs ~0.1 s a world, and every run of a recipe names the same one)."""
    p = paths.spec_path(name_or_path, paths.WORLDS)
    try:
        text = p.read_text()
    except OSError as exc:
        raise WorldSpecError(f"{p}: cannot read world spec ({exc.strerror})") from exc
    key = (str(p), text)
    if key not in _LOADED:
        _LOADED[key] = parse_world(text, str(p))
    return _LOADED[key]
