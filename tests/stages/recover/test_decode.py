"""The decoder's path: every step reachable from the one before within what the odometry drove."""

from __future__ import annotations

import numpy as np

from pipeline.core import tables
from pipeline.core.paths import DataPaths
from pipeline.formats.catalog import trace_model
from pipeline.formats.rosbag import load_config, read_bag
from pipeline.model.arcs import arc_model
from pipeline.stages.recover import track
from pipeline.stages.recover.decode import MOTION_SCALE, MOTION_SIGMA_M, decode
from tests.stages.recover.conftest import bag_of


def test_the_path_moves_as_far_as_the_odometry(warehouse: DataPaths) -> None:
    trace = "run-0000"
    world = trace_model(warehouse, trace).world
    am = arc_model(world)
    c = read_bag(bag_of(warehouse, trace), load_config(warehouse.root))
    assert c.clouds is not None and c.odom is not None
    t = tables.read_partition("steps", warehouse.steps, trace)["t_ns"].to_numpy()
    n = t.size
    o = track.odometry_distance(c.odom.stamp, c.odom.cols["x"], c.odom.cols["y"], c.odom.cols["vx"])
    o_step = np.interp(t.astype(float), c.odom.stamp.astype(float), o)
    delta = np.r_[0.0, np.diff(o_step)]
    cl = c.clouds
    m = int(cl.offsets[n])
    path = decode(am, cl.offsets[: n + 1], cl.x[:m], cl.y[:m], cl.yaw[:m], cl.weight[:m], delta)
    assert path.shape == (n,) and path.min() >= 0
    _, p = track.walk(am, path, delta)
    moved = np.diff(p)
    tol = 4 * (MOTION_SIGMA_M + MOTION_SCALE * delta[1:]) + 1e-9
    assert (np.abs(moved - delta[1:]) <= tol).all()
    # the path ends where the cloud's weighted mean ends, within a metre
    lo, hi = int(cl.offsets[n - 1]), int(cl.offsets[n])
    w = cl.weight[lo:hi] / cl.weight[lo:hi].sum()
    end = np.array([w @ cl.x[lo:hi], w @ cl.y[lo:hi]])
    assert np.hypot(*(end - [am.state_x[path[-1]], am.state_y[path[-1]]])) < 1.0
