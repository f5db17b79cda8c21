"""Value checks of what a bag's messages say: a message whose values are not finite, are
degenerate (a zero or non-finite quaternion gives a NaN yaw), lie absurdly far away or command
an absurd speed is dropped, and the bag says how many of each topic's were dropped and why."""

from __future__ import annotations

import numpy as np

MAX_COORD_M = 1e6  # no site is 1000 km across: a coordinate beyond is a corrupt value
_BAD = "non-finite or degenerate values"


def finite_near(*cols: np.ndarray) -> np.ndarray:
    """Rows whose values are all finite and within MAX_COORD_M of the origin (n,) bool."""
    ok = np.ones(cols[0].shape[0], dtype=bool)
    for c in cols:
        ok &= np.isfinite(c) & (np.abs(c) <= MAX_COORD_M)
    return ok


def pose_rows(x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Poses with a finite, near position and a yaw (NaN where the quaternion was degenerate)."""
    return np.asarray(finite_near(x, y) & np.isfinite(yaw))


def covariance_rows(cov: np.ndarray) -> np.ndarray:
    """6x6 covariances (n, 36) that are finite, with non-negative x, y and yaw variances."""
    diag = cov[:, [0, 7, 35]]
    return np.asarray(np.isfinite(cov).all(axis=1) & (diag >= 0).all(axis=1))


def speed_rows(vx: np.ndarray, wz: np.ndarray, max_speed_m_s: float) -> np.ndarray:
    """Velocity commands that are finite and no faster than max_speed_m_s."""
    return np.asarray(np.isfinite(vx) & np.isfinite(wz) & (np.abs(vx) <= max_speed_m_s))


def particle_rows(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Particles with a usable pose and a finite, non-negative weight."""
    return np.asarray(pose_rows(x, y, yaw) & np.isfinite(w) & (w >= 0))


def dropped_note(topic: str, stamp: np.ndarray, ok: np.ndarray, why: str = _BAD) -> str | None:
    """What dropping the rows not ``ok`` loses, on one line, or None when none is dropped."""
    bad = np.flatnonzero(~ok)
    if not bad.size:
        return None
    return (
        f"dropped {bad.size} of {ok.size} {topic} messages ({why}; the first stamped "
        f"{int(stamp[bad[0]]) / 1e9:.3f} s)"
    )
