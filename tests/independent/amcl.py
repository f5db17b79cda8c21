"""Odometry with drift and an AMCL-like localiser, from a run's true samples.

Odometry integrates the true motion with a per-run scale error on distance and on turning
(up to ``drift``, 2%) and a small per-step noise. The localiser updates, as AMCL does, only
when the odometry says the robot moved ``update_m`` or turned ``update_rad`` since its last
update (so never while stopped). Its estimate is the true pose plus a slowly varying error;
its cloud is ``particles`` poses around the estimate (``sigma_m``); a share ``bimodal`` of
updates put a third of the particles 1.5-3 m ahead of or behind the robot along its heading.
amcl_pose is the mean and covariance of the main cluster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tests.independent.robot import Samples


@dataclass(frozen=True)
class Localiser:
    particles: int = 100
    sigma_m: float = 0.12
    sigma_rad: float = 0.05
    update_m: float = 0.25
    update_rad: float = 0.2
    bimodal: float = 0.05
    bimodal_m: tuple[float, float] = (1.5, 3.0)
    error_m: float = 0.04  # sd of the estimate's error (correlated from update to update)
    error_rad: float = 0.02
    drift: float = 0.02


@dataclass
class Odometry:
    x: np.ndarray  # odom frame, starts at 0, 0, 0
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray  # measured velocities
    w: np.ndarray


def odometry(s: Samples, loc: Localiser, rng: np.random.Generator) -> Odometry:
    """Dead reckoning of the true increments with a per-run scale error of up to ``drift``."""
    c, sn = np.cos(s.yaw[:-1]), np.sin(s.yaw[:-1])
    dx, dy = np.diff(s.x), np.diff(s.y)
    ds = dx * c + dy * sn  # forward in the robot frame
    dyaw = (np.diff(s.yaw) + np.pi) % (2 * np.pi) - np.pi
    k_lin, k_ang = 1.0 + rng.uniform(-loc.drift, loc.drift, size=2)
    ds_m = ds * k_lin * (1.0 + rng.normal(0.0, 0.002, size=ds.size))
    dyaw_m = dyaw * k_ang + rng.normal(0.0, 1e-4, size=ds.size) * (np.abs(ds) > 0)
    yaw = np.concatenate([[0.0], np.cumsum(dyaw_m)])
    mid = yaw[:-1] + dyaw_m / 2
    x = np.concatenate([[0.0], np.cumsum(ds_m * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds_m * np.sin(mid))])
    dt = np.diff(s.t) / 1e9
    v = np.concatenate([ds_m / dt, [0.0]])
    w = np.concatenate([dyaw_m / dt, [0.0]])
    return Odometry(x, y, (yaw + np.pi) % (2 * np.pi) - np.pi, v, w)


def update_indices(odom: Odometry, loc: Localiser) -> np.ndarray:
    """Sample indices of the localiser's updates: the first sample, then each sample where the
    odometry moved ``update_m`` or turned ``update_rad`` since the last update."""
    out = [0]
    lx, ly, lyaw = odom.x[0], odom.y[0], odom.yaw[0]
    x, y, yaw = odom.x.tolist(), odom.y.tolist(), odom.yaw.tolist()
    m2, r = loc.update_m**2, loc.update_rad
    pi, tau = np.pi, 2 * np.pi
    for i in range(1, len(x)):
        dx, dy = x[i] - lx, y[i] - ly
        da = abs((yaw[i] - lyaw + pi) % tau - pi)
        if dx * dx + dy * dy >= m2 or da >= r:
            out.append(i)
            lx, ly, lyaw = x[i], y[i], yaw[i]
    return np.asarray(out, dtype=np.int64)


@dataclass
class Clouds:
    """K updates of P particles: poses (K, P) and weights (K, P); the estimate (K,) with its
    covariance terms; ``bimodal`` (K,) bool."""

    idx: np.ndarray
    px: np.ndarray
    py: np.ndarray
    pyaw: np.ndarray
    pw: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    eyaw: np.ndarray
    cov_xx: np.ndarray
    cov_xy: np.ndarray
    cov_yy: np.ndarray
    cov_aa: np.ndarray
    bimodal: np.ndarray


def clouds(s: Samples, idx: np.ndarray, loc: Localiser, rng: np.random.Generator) -> Clouds:
    k, p = idx.size, loc.particles
    tx, ty, tyaw = s.x[idx], s.y[idx], s.yaw[idx]
    # AR(1) error of the estimate from update to update
    a = 0.9
    innov = rng.normal(0.0, 1.0, size=(k, 3)) * np.sqrt(1 - a * a)
    err = np.empty((k, 3))
    err[0] = rng.normal(0.0, 1.0, size=3)
    for i in range(1, k):
        err[i] = a * err[i - 1] + innov[i]
    ex = tx + err[:, 0] * loc.error_m
    ey = ty + err[:, 1] * loc.error_m
    eyaw = tyaw + err[:, 2] * loc.error_rad
    px = ex[:, None] + rng.normal(0.0, loc.sigma_m, size=(k, p))
    py = ey[:, None] + rng.normal(0.0, loc.sigma_m, size=(k, p))
    pyaw = eyaw[:, None] + rng.normal(0.0, loc.sigma_rad, size=(k, p))
    main = np.ones((k, p), dtype=bool)
    bimodal = rng.random(k) < loc.bimodal
    third = p // 3
    for i in np.flatnonzero(bimodal).tolist():
        off = rng.uniform(*loc.bimodal_m) * rng.choice([-1.0, 1.0])
        chosen = rng.choice(p, size=third, replace=False)
        px[i, chosen] += off * np.cos(tyaw[i])
        py[i, chosen] += off * np.sin(tyaw[i])
        main[i, chosen] = False
    pw = np.exp(rng.normal(0.0, 0.3, size=(k, p)))
    pw /= pw.sum(axis=1, keepdims=True)
    wm = pw * main
    wm /= wm.sum(axis=1, keepdims=True)
    mx, my = (wm * px).sum(axis=1), (wm * py).sum(axis=1)
    myaw = np.arctan2((wm * np.sin(pyaw)).sum(axis=1), (wm * np.cos(pyaw)).sum(axis=1))
    ddx, ddy = px - mx[:, None], py - my[:, None]
    dda = (pyaw - myaw[:, None] + np.pi) % (2 * np.pi) - np.pi
    wrap = (pyaw + np.pi) % (2 * np.pi) - np.pi
    return Clouds(
        idx,
        px,
        py,
        wrap,
        pw,
        mx,
        my,
        myaw,
        (wm * ddx * ddx).sum(axis=1),
        (wm * ddx * ddy).sum(axis=1),
        (wm * ddy * ddy).sum(axis=1),
        (wm * dda * dda).sum(axis=1),
        bimodal,
    )
