"""Compile a world into the navigation module's POMDP.

Cells: every node is a cell, shared by every arc that meets there; an arc of L metres adds the
segments(L) - 1 interior cells evenly spaced between its nodes (about 1 m apart, see
world.arc_cells), which belong to that arc alone. Headings are relative to the graph: each cell
has one heading along every link that leaves it (a link joins two cells of one arc) and a wall
heading at each of its four base directions that no link comes within 45 degrees of; the base
directions are the cell's frame angle + k x 90 degrees, the frame being the four-fold circular
mean of its link directions (an arc's direction on its interior cells, so those have along,
left, against, right). Headings are ordered counterclockwise, the first one nearest the frame.
On a grid world (axis-aligned arcs, integer metres) every cell gets exactly the four compass
headings 0 = east, 1 = north, 2 = west, 3 = south; a junction of d arcs at any angle gets d or
more. State id = cell_state_ptr[cell] + heading (= 4 * cell + heading on a grid world).

Actions: 0 forward, 1 turn left, 2 turn right, 3 stop. Forward follows the link ahead and arrives
facing the heading of the next cell nearest to the direction of travel (a wall ahead: no move);
a turn goes to the next heading counterclockwise (left) or clockwise (right). An observation is
three abstract sonar features (left, front, right), each 0 wall / 1 opening / 2 door, coded
left*9 + front*3 + right; left and right look along the headings nearest to +-90 degrees. A
link is an opening (a door if its arc is one), a wall heading a wall, except beside an arc's
interior cell that the world marks open on that side (Arc.left / Arc.right, from a site's map).
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pipeline.model.world import Noise, World, arc_cells

FORWARD, LEFT, RIGHT, STOP = 0, 1, 2, 3
ACTIONS = ("forward", "turn_left", "turn_right", "stop")
FEATURES = ("wall", "opening", "door")
N_OBS = 27
DIRS = np.array([(1, 0), (0, 1), (-1, 0), (0, -1)], dtype=np.int64)


def obs_code(left: int, front: int, right: int) -> int:
    return left * 9 + front * 3 + right


def obs_parts(code: int) -> tuple[int, int, int]:
    return code // 9, (code // 3) % 3, code % 3


@dataclass(frozen=True, eq=False)
class Model:
    """The compiled POMDP of one world under one noise model.

    Shapes: C cells, H = the most headings of a cell (4 on a grid world), S = sum of the cells'
    heading counts (4C on a grid world), A = 4 actions, 27 observation codes.
    """

    world: World
    noise: Noise
    hash: str
    cell_xy: np.ndarray  # (C, 2) metres: int64 on a grid world, float64 on an imported one
    cell_node: np.ndarray  # (C,) int64 index into node_ids, -1 for arc interiors
    cell_arc: np.ndarray  # (C,) int64 arc id of an interior cell, -1 for node cells
    node_ids: tuple[str, ...]
    node_cell: dict[str, int]
    nbr: np.ndarray  # (C, H) int64 neighbour cell per heading, -1 = wall or no such heading
    nbr_arc: np.ndarray  # (C, H) int64 arc id of the link to that neighbour, -1 = none
    trans: tuple[sp.csr_matrix, ...]  # per action, (S, S), row = from state, P(to | from, a)
    obs_lik: np.ndarray  # (S, 27) float64, P(observation | state)
    true_obs: np.ndarray  # (S,) int64, the noise-free observation code of each state
    state_arc_ptr: np.ndarray  # (S + 1,) CSR pointers into state_arc_idx
    state_arc_idx: np.ndarray  # arc ids each state may belong to
    cell_state_ptr: np.ndarray  # (C + 1,) int64: the states of cell c are ptr[c] .. ptr[c+1]-1
    state_cell: np.ndarray  # (S,) int64 cell of each state
    state_heading: np.ndarray  # (S,) int64 heading index of each state within its cell
    heading_deg: np.ndarray  # (C, H) float64 direction of each heading, degrees ccw from +x; nan
    arrive: np.ndarray  # (C, H) int64 heading on arrival at nbr[c, h], -1 = none
    step_m: np.ndarray  # (S,) float64 length of the link ahead, m (1.0 facing a wall)
    turn_deg: np.ndarray  # (S, 2) float64 degrees a left, a right turn rotates (90 on a grid)

    @property
    def n_cells(self) -> int:
        return int(self.cell_xy.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.state_cell.shape[0])

    def n_headings(self, c: int) -> int:
        return int(self.cell_state_ptr[c + 1] - self.cell_state_ptr[c])

    def state(self, c: int, h: int) -> int:
        """The state id of heading h in cell c."""
        return int(self.cell_state_ptr[c] + h)

    def state_pose(self, s: int) -> tuple[float, float, float]:
        """The metric pose of a state: its cell's x, y (m) and its heading's yaw (rad, ccw from +x)."""
        c = int(self.state_cell[s])
        deg = float(self.heading_deg[c, int(self.state_heading[s])])
        return float(self.cell_xy[c, 0]), float(self.cell_xy[c, 1]), math.radians(deg)

    def pose_state(self, x: float, y: float, yaw_rad: float) -> int:
        """The state of a metric pose: the nearest cell, facing its heading nearest to yaw."""
        d = np.hypot(self.cell_xy[:, 0] - x, self.cell_xy[:, 1] - y)
        c = int(np.argmin(d))
        return self.state(c, _nearest(self.heading_deg[c], math.degrees(yaw_rad)))

    def arcs_of_state(self, s: int) -> np.ndarray:
        return self.state_arc_idx[self.state_arc_ptr[s] : self.state_arc_ptr[s + 1]]

    def arc_between(self, c1: int, c2: int) -> int:
        """The arc id linking two adjacent cells, or -1 if they are not adjacent."""
        for h in range(self.nbr.shape[1]):
            if self.nbr[c1, h] == c2:
                return int(self.nbr_arc[c1, h])
        return -1


def model_hash(world: World, noise: Noise) -> str:
    key = f"{world.hash}|{noise.sensor_false!r}|{noise.advance!r}|{noise.turn_fail!r}"
    return hashlib.sha256(key.encode()).hexdigest()[:16]


_CACHE: dict[str, Model] = {}


def compile_world(world: World, noise: Noise | None = None) -> Model:
    """Compile a world (under its own noise model unless one is given) into its POMDP.

    Memoised by model hash: the same world text and noise give the same model object.
    """
    noise = noise or world.noise
    key = model_hash(world, noise)
    if key not in _CACHE:
        _CACHE[key] = _compile(world, noise)
    return _CACHE[key]


def _angle(dx: float, dy: float) -> float:
    """Direction of (dx, dy) in degrees ccw from +x, in [0, 360), rounded to 1e-9 degrees."""
    return round(math.degrees(math.atan2(dy, dx)) % 360.0, 9) % 360.0


def _gap(a: float, b: float) -> float:
    """Angle between two directions, degrees in [0, 180]."""
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def _nearest(angles: np.ndarray, target: float) -> int:
    """Index of the direction nearest to target (ties: the lower index); nan entries skipped."""
    best, best_gap = -1, math.inf
    for i, a in enumerate(angles.tolist()):
        if not math.isnan(a) and _gap(a, target) < best_gap:
            best, best_gap = i, _gap(a, target)
    return best


def _frame(dirs: list[float]) -> float:
    """The four-fold circular mean of directions (degrees, in [0, 90)): the cell's base frame."""
    sx = sum(math.cos(math.radians(4.0 * a)) for a in dirs)
    sy = sum(math.sin(math.radians(4.0 * a)) for a in dirs)
    if math.hypot(sx, sy) < 1e-9:
        return 0.0
    return round(math.degrees(math.atan2(sy, sx)) / 4.0, 9) % 90.0 + 0.0


# one heading of a cell: direction (degrees), neighbour cell (-1 = wall), arc id, link length (m)
Heading = tuple[float, int, int, float]


def cell_headings(links: list[tuple[float, int, int, float]]) -> list[Heading]:
    """A cell's headings from its links (direction, neighbour, arc, length), ccw from its frame.

    One heading per link, plus a wall at each base direction (frame + k x 90) more than 45
    degrees from every link.
    """
    phi = _frame([d for d, _, _, _ in links])
    out: list[Heading] = list(links)
    for k in range(4):
        base = (phi + 90.0 * k) % 360.0
        if all(_gap(base, d) > 45.0 for d, _, _, _ in links):
            out.append((base, -1, -1, 1.0))
    out.sort(key=lambda t: ((t[0] - phi + 45.0) % 360.0, t[0]))
    return out


def _compile(world: World, noise: Noise) -> Model:
    node_ids = tuple(sorted(world.nodes))
    xy: list[tuple[float, float]] = []
    cell_node: list[int] = []
    cell_arc: list[int] = []
    node_cell: dict[str, int] = {}
    for i, nid in enumerate(node_ids):
        n = world.nodes[nid]
        node_cell[nid] = len(xy)
        xy.append((n.x, n.y))
        cell_node.append(i)
        cell_arc.append(-1)
    links: list[tuple[int, int, int]] = []
    open_sides: dict[int, tuple[float, bool, bool]] = {}  # cell: arc direction, left, right open
    for aid in sorted(world.arcs):
        arc = world.arcs[aid]
        u, v = world.nodes[arc.u], world.nodes[arc.v]
        chain = [node_cell[arc.u]]
        for i, cxy_ in enumerate(arc_cells(u, v)):
            if "o" in arc.left + arc.right:
                left, right = arc.left[i : i + 1] == "o", arc.right[i : i + 1] == "o"
                open_sides[len(xy)] = (_angle(v.x - u.x, v.y - u.y), left, right)
            chain.append(len(xy))
            xy.append(cxy_)
            cell_node.append(-1)
            cell_arc.append(aid)
        chain.append(node_cell[arc.v])
        links.extend((a, b, aid) for a, b in itertools.pairwise(chain))
    n_cells = len(xy)
    fxy = np.array(xy, dtype=np.float64).reshape(n_cells, 2)
    # a grid world keeps integer metres, as it always had
    cxy = fxy if world.site is not None else fxy.astype(np.int64)
    out_links: list[list[tuple[float, int, int, float]]] = [[] for _ in range(n_cells)]
    for a, b, aid in links:
        dx, dy = float(fxy[b, 0] - fxy[a, 0]), float(fxy[b, 1] - fxy[a, 1])
        length = math.hypot(dx, dy)
        out_links[a].append((_angle(dx, dy), b, aid, length))
        out_links[b].append((_angle(-dx, -dy), a, aid, length))
    heads = [cell_headings(ls) for ls in out_links]
    n_head = np.array([len(h) for h in heads], dtype=np.int64)
    H = int(n_head.max()) if n_cells else 4
    nbr = np.full((n_cells, H), -1, dtype=np.int64)
    nbr_arc = np.full((n_cells, H), -1, dtype=np.int64)
    heading_deg = np.full((n_cells, H), np.nan)
    for c, hs in enumerate(heads):
        for h, (deg, nb, aid, _) in enumerate(hs):
            nbr[c, h], nbr_arc[c, h], heading_deg[c, h] = nb, aid, deg
    arrive = np.full((n_cells, H), -1, dtype=np.int64)
    for c, hs in enumerate(heads):
        for h, (deg, nb, _, _) in enumerate(hs):
            if nb >= 0:
                arrive[c, h] = _nearest(heading_deg[nb], deg)
    ptr = np.zeros(n_cells + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(n_head)
    state_cell = np.repeat(np.arange(n_cells, dtype=np.int64), n_head)
    state_heading = np.arange(int(ptr[-1]), dtype=np.int64) - ptr[state_cell]
    step_m = np.array([t[3] for hs in heads for t in hs], dtype=np.float64)
    turn_deg = np.array(
        [
            ((hs[(h + 1) % len(hs)][0] - d) % 360.0, (d - hs[h - 1][0]) % 360.0)
            for hs in heads
            for h, (d, _, _, _) in enumerate(hs)
        ],
        dtype=np.float64,
    ).reshape(-1, 2)

    trans = _transitions(nbr, arrive, ptr, noise)
    true_obs, obs_lik = _observations(world, nbr, nbr_arc, heading_deg, ptr, noise, open_sides)

    at_node: dict[str, list[int]] = {}
    for each in world.arcs.values():  # World.arcs_of, for every node at once
        for nid in {each.u, each.v}:
            at_node.setdefault(nid, []).append(each.id)
    arc_ptr = [0]
    idx: list[int] = []
    for c in range(n_cells):
        if cell_arc[c] >= 0:
            arcs = [cell_arc[c]]
        else:
            arcs = sorted(at_node.get(node_ids[cell_node[c]], []))
        for _ in range(int(n_head[c])):
            idx.extend(arcs)
            arc_ptr.append(len(idx))
    return Model(
        world=world,
        noise=noise,
        hash=model_hash(world, noise),
        cell_xy=cxy,
        cell_node=np.array(cell_node, dtype=np.int64),
        cell_arc=np.array(cell_arc, dtype=np.int64),
        node_ids=node_ids,
        node_cell=node_cell,
        nbr=nbr,
        nbr_arc=nbr_arc,
        trans=trans,
        obs_lik=obs_lik,
        true_obs=true_obs,
        state_arc_ptr=np.array(arc_ptr, dtype=np.int64),
        state_arc_idx=np.array(idx, dtype=np.int64),
        cell_state_ptr=ptr,
        state_cell=state_cell,
        state_heading=state_heading,
        heading_deg=heading_deg,
        arrive=arrive,
        step_m=step_m,
        turn_deg=turn_deg,
    )


def advance(nbr: np.ndarray, arrive: np.ndarray, c: int, h: int, k: int) -> tuple[int, int]:
    """The (cell, heading) reached by moving k links ahead from heading h of cell c.

    Each move arrives facing the next cell's heading nearest to the direction of travel; a wall
    ahead stops the move.
    """
    for _ in range(k):
        nxt = nbr[c, h]
        if nxt < 0:
            break
        c, h = int(nxt), int(arrive[c, h])
    return c, h


def _transitions(
    nbr: np.ndarray, arrive: np.ndarray, ptr: np.ndarray, noise: Noise
) -> tuple[sp.csr_matrix, ...]:
    n_cells = nbr.shape[0]
    S = int(ptr[-1])
    mats = []
    for action in range(4):
        acc: dict[tuple[int, int], float] = {}
        for c in range(n_cells):
            base, nh = int(ptr[c]), int(ptr[c + 1] - ptr[c])
            for h in range(nh):
                s = base + h
                if action == FORWARD:
                    outs = []
                    for k, p in enumerate(noise.advance):
                        c2, h2 = advance(nbr, arrive, c, h, k)
                        outs.append((int(ptr[c2]) + h2, p))
                elif action in (LEFT, RIGHT):
                    h2 = (h + 1) % nh if action == LEFT else (h + nh - 1) % nh
                    outs = [(base + h2, 1.0 - noise.turn_fail), (s, noise.turn_fail)]
                else:
                    outs = [(s, 1.0)]
                for s2, p in outs:
                    if p > 0:
                        acc[(s, s2)] = acc.get((s, s2), 0.0) + p
        keys = sorted(acc)
        rows = np.array([k[0] for k in keys], dtype=np.int64)
        cols = np.array([k[1] for k in keys], dtype=np.int64)
        vals = np.array([acc[k] for k in keys])
        mats.append(sp.csr_matrix((vals, (rows, cols)), shape=(S, S)))
    return tuple(mats)


def _observations(
    world: World,
    nbr: np.ndarray,
    nbr_arc: np.ndarray,
    heading_deg: np.ndarray,
    ptr: np.ndarray,
    noise: Noise,
    open_sides: dict[int, tuple[float, bool, bool]],
) -> tuple[np.ndarray, np.ndarray]:
    n_cells = nbr.shape[0]
    feat = np.zeros(nbr.shape, dtype=np.int64)
    for c in range(n_cells):
        for h in range(nbr.shape[1]):
            if nbr[c, h] >= 0:
                feat[c, h] = 2 if world.arcs[int(nbr_arc[c, h])].type == "door" else 1
    for c, (along, left_open, right_open) in open_sides.items():  # open space, no link
        for side, is_open in ((along + 90.0, left_open), (along - 90.0, right_open)):
            if is_open:
                feat[c, _nearest(heading_deg[c], side)] = 1
    S = int(ptr[-1])
    true_obs = np.zeros(S, dtype=np.int64)
    e = noise.sensor_false
    lik = np.ones((S, N_OBS))
    codes = np.arange(N_OBS)
    parts = np.stack([codes // 9, (codes // 3) % 3, codes % 3], axis=1)  # (27, 3)
    for c in range(n_cells):
        for h in range(int(ptr[c + 1] - ptr[c])):
            s = int(ptr[c]) + h
            deg = float(heading_deg[c, h])
            left = _nearest(heading_deg[c], deg + 90.0)
            right = _nearest(heading_deg[c], deg - 90.0)
            truth = (feat[c, left], feat[c, h], feat[c, right])
            true_obs[s] = obs_code(*truth)
            match = parts == np.array(truth)
            lik[s] = np.prod(np.where(match, 1.0 - e, e / 2.0), axis=1)
    return true_obs, lik
