"""One most likely path of a bag over its arc-position states (model/arcs.py): a Viterbi pass.

Evidence of step k (an AMCL update) is its particle cloud, taken as a mixture: the likelihood
of state s is ``sum_j w_j N(|p_s - p_j|; SIGMA_M) exp(KAPPA (cos(h_s - yaw_j) - 1))`` (no
heading term at a node, where the robot turns), floored at ``LOG_FLOOR`` so that no single
cloud rules a state out (bimodal clouds, a kidnapped estimate). Motion from step k-1 to k is
the odometry's distance ``delta_k``: the path moves forward along the graph (through a node
onto any arc leaving it, the way back included) by a route distance D with log weight
``-(D - delta_k)^2 / (2 sigma^2)``, ``sigma = MOTION_SIGMA_M + MOTION_SCALE * delta_k``, D
within 4 sigma of delta_k. So the path never moves faster than the odometry did, and two
arcs are never held at once. States more than ``BEAM`` below the best are not expanded.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.model.arcs import GRID_M, ArcModel
from pipeline.stages.recover.route import ROUTE_PENALTY

SIGMA_M = 0.2  # emission kernel around a particle, m
KAPPA = 2.0  # von Mises concentration of the heading term
LOG_FLOOR = -12.0  # the least log likelihood a cloud gives any state
MOTION_SIGMA_M = 0.08  # route distance vs odometry distance: the spread at rest, m
MOTION_SCALE = 0.05  # and its growth per metre moved
BEAM = 40.0  # nats below the best at which a state is dropped
NEAR_M = 0.8  # a cloud reaches the states this close to one of its particles


@njit(cache=True)
def _emit(
    lo: int,
    hi: int,
    px: np.ndarray,
    py: np.ndarray,
    pc: np.ndarray,
    ps: np.ndarray,
    lw: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    sh: np.ndarray,
    x0: float,
    y0: float,
    g: float,
    gx: int,
    gy: int,
    gptr: np.ndarray,
    gstate: np.ndarray,
    cmark: np.ndarray,
    tag: int,
    touched: np.ndarray,
    em: np.ndarray,
) -> int:
    """Log likelihoods of the states near the particles lo..hi (cos, sin of their yaw in pc,
    ps) into em; returns how many states it touched (listed in touched[:count])."""
    count = 0
    reach = int(NEAR_M / g) + 1
    for j in range(lo, hi):
        cx = int((px[j] - x0) // g)
        cy = int((py[j] - y0) // g)
        for ix in range(max(cx - reach, 0), min(cx + reach + 1, gx)):
            for iy in range(max(cy - reach, 0), min(cy + reach + 1, gy)):
                c = ix * gy + iy
                if cmark[c] != tag:  # each grid cell's states once
                    cmark[c] = tag
                    for q in range(gptr[c], gptr[c + 1]):
                        touched[count] = gstate[q]
                        count += 1
    inv = 1.0 / (2.0 * SIGMA_M * SIGMA_M)
    for i in range(count):
        s = touched[i]
        node = np.isnan(sh[s])
        ch = 0.0 if node else np.cos(sh[s])
        shh = 0.0 if node else np.sin(sh[s])
        tot = 0.0
        for j in range(lo, hi):
            dx = sx[s] - px[j]
            dy = sy[s] - py[j]
            v = (dx * dx + dy * dy) * inv
            if v > 40.0:  # a particle this far adds nothing a float can hold
                continue
            v = lw[j] - v
            if not node:
                v += KAPPA * (ch * pc[j] + shh * ps[j] - 1.0)
            tot += np.exp(v)
        em[s] = max(np.log(tot), LOG_FLOOR) if tot > 0.0 else LOG_FLOOR
    return count


@njit(cache=True)
def _viterbi(
    offsets: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    pyaw: np.ndarray,
    lw: np.ndarray,
    delta: np.ndarray,
    sx: np.ndarray,
    sy: np.ndarray,
    sh: np.ndarray,
    sarc: np.ndarray,
    spos: np.ndarray,
    length: np.ndarray,
    pieces: np.ndarray,
    base: np.ndarray,
    end: np.ndarray,
    out_ptr: np.ndarray,
    out_arc: np.ndarray,
    x0: float,
    y0: float,
    g: float,
    gx: int,
    gy: int,
    gptr: np.ndarray,
    gstate: np.ndarray,
    start: np.ndarray,
    route_ptr: np.ndarray,
    route_arc: np.ndarray,
    route_penalty: float,
) -> np.ndarray:
    n_steps = delta.size
    arc_ok = np.zeros(length.size, dtype=np.bool_)
    node_ok = np.zeros(out_ptr.size - 1, dtype=np.bool_)
    n = sx.size
    cmark = np.full(gx * gy, -1, dtype=np.int64)
    pc, ps = np.cos(pyaw), np.sin(pyaw)
    touched = np.empty(n, dtype=np.int64)
    em = np.full(n, LOG_FLOOR)
    score = np.full(n, LOG_FLOOR)
    new = np.empty(n)
    bp = np.full((n_steps, n), -1, dtype=np.int32)
    cnt = _emit(
        offsets[0], offsets[1], px, py, pc, ps, lw, sx, sy, sh,
        x0, y0, g, gx, gy, gptr, gstate, cmark, 0, touched, em,
    )  # fmt: skip
    for i in range(cnt):
        score[touched[i]] = em[touched[i]]
    for i in range(cnt):
        em[touched[i]] = LOG_FLOOR
    st_d = np.empty(64, dtype=np.int64)
    st_s = np.empty(64)
    st_a = np.empty(64)
    for k in range(1, n_steps):
        d_k = delta[k]
        sig = MOTION_SIGMA_M + MOTION_SCALE * d_k
        lo_d = max(0.0, d_k - 4.0 * sig)
        hi_d = d_k + 4.0 * sig
        inv = 1.0 / (2.0 * sig * sig)
        top = score.max()
        new[:] = -1e300
        for src in range(n):
            sc = score[src]
            if sc < top - BEAM:
                continue
            sp = 0
            if sarc[src] < 0:  # a node: stay, or leave by any arc
                if lo_d <= 0.0:
                    v = sc - d_k * d_k * inv
                    if v > new[src]:
                        new[src] = v
                        bp[k, src] = src
                for q in range(out_ptr[src], out_ptr[src + 1]):
                    st_d[sp], st_s[sp], st_a[sp] = out_arc[q], 0.0, 0.0
                    sp += 1
            else:
                d = sarc[src]
                if lo_d <= 0.0:
                    v = sc - d_k * d_k * inv
                    if v > new[src]:
                        new[src] = v
                        bp[k, src] = src
                st_d[0], st_s[0], st_a[0] = d, spos[src] * length[d] / pieces[d], 0.0
                sp = 1
            while sp > 0:
                sp -= 1
                d, s0, acc = st_d[sp], st_s[sp], st_a[sp]
                step = length[d] / pieces[d]
                for j in range(int(s0 / step + 0.5) + 1, pieces[d]):
                    dist = acc + j * step - s0
                    if dist > hi_d:
                        break
                    if dist >= lo_d:
                        t = base[d] + j - 1
                        v = sc - (dist - d_k) ** 2 * inv
                        if v > new[t]:
                            new[t] = v
                            bp[k, t] = src
                dist = acc + length[d] - s0
                if dist <= hi_d:
                    t = end[d]
                    if dist >= lo_d:
                        v = sc - (dist - d_k) ** 2 * inv
                        if v > new[t]:
                            new[t] = v
                            bp[k, t] = src
                    for q in range(out_ptr[t], out_ptr[t + 1]):
                        if sp < st_d.size:
                            st_d[sp], st_s[sp], st_a[sp] = out_arc[q], 0.0, dist
                            sp += 1
        cnt = _emit(
            offsets[k], offsets[k + 1], px, py, pc, ps, lw, sx, sy, sh,
            x0, y0, g, gx, gy, gptr, gstate, cmark, k, touched, em,
        )  # fmt: skip
        for s in range(n):
            score[s] = new[s] + em[s] if new[s] > -1e299 else -1e300
        for i in range(cnt):
            em[touched[i]] = LOG_FLOOR
        if route_ptr[k + 1] > route_ptr[k]:  # the route server names the edge driven
            for q in range(route_ptr[k], route_ptr[k + 1]):
                d = route_arc[q]
                arc_ok[d] = True
                node_ok[start[d]] = True
                node_ok[end[d]] = True
            for s in range(n):
                ok = arc_ok[sarc[s]] if sarc[s] >= 0 else node_ok[s]
                if not ok:
                    score[s] -= route_penalty
            arc_ok[:] = False
            node_ok[:] = False
    path = np.empty(n_steps, dtype=np.int32)
    path[-1] = np.argmax(score)
    for k in range(n_steps - 1, 0, -1):
        path[k - 1] = bp[k, path[k]]
    return path


def decode(
    am: ArcModel,
    offsets: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    weight: np.ndarray,
    delta: np.ndarray,
    route: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The most likely state of each step (K,) int32, from the clouds (particles
    ``offsets[k]:offsets[k+1]``, map frame m/rad, weights >= 0) and the odometry distance since
    the previous step ``delta`` (K,) m; ``route``: the directed arcs the route server tracks at
    each step (route.step_mask), as evidence."""
    ptr, arcs = (
        route if route is not None else (np.zeros(offsets.size, np.int64), np.zeros(0, np.int64))
    )
    w = np.asarray(weight, dtype=np.float64)
    step = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    tot = np.bincount(step, weights=w, minlength=offsets.size - 1)
    counts = np.diff(offsets).astype(np.float64)
    share = np.where(tot[step] > 0, w / np.where(tot[step] > 0, tot[step], 1.0), 1 / counts[step])
    lw = np.log(np.maximum(share, 1e-300))
    return np.asarray(
        _viterbi(
            offsets.astype(np.int64),
            x.astype(np.float64),
            y.astype(np.float64),
            yaw.astype(np.float64),
            lw,
            delta.astype(np.float64),
            am.state_x,
            am.state_y,
            am.state_h,
            am.state_arc,
            am.state_pos,
            am.length,
            am.pieces,
            am.base,
            am.end,
            am.out_ptr,
            am.out_arc,
            am.grid_origin[0],
            am.grid_origin[1],
            GRID_M,
            am.grid_shape[0],
            am.grid_shape[1],
            am.grid_ptr,
            am.grid_state,
            am.start,
            ptr.astype(np.int64),
            arcs.astype(np.int64),
            ROUTE_PENALTY,
        )
    )
