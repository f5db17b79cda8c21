"""Node crossings: the instants the robot reached and left a node, from the odometry."""

from __future__ import annotations

import numpy as np

from pipeline.stages.recover.track import crossing_times, odometry_distance

S = 1_000_000_000


def _drive() -> tuple[np.ndarray, np.ndarray]:
    """20 Hz odometry: 2 m at 0.5 m/s, 2 s turning in place, 2 m more."""
    t = np.arange(0, 10 * S + 1, S // 20)
    v = np.where((t < 4 * S) | (t >= 6 * S), 0.5, 0.0)
    x = np.r_[0.0, np.cumsum(v[1:] * 0.05)]
    return t, odometry_distance(t, x, np.zeros_like(x), v)


def test_a_turn_in_place_is_between_reaching_and_leaving() -> None:
    t, o = _drive()
    arrive, leave = crossing_times(t, o, 2.03)  # a crossing estimated 3 cm off
    assert abs(arrive - 4 * S) <= S // 20 and abs(leave - 6 * S) <= S // 20


def test_a_node_driven_through_is_one_instant() -> None:
    t, o = _drive()
    arrive, leave = crossing_times(t, o, 3.0)
    assert arrive == leave and abs(arrive - 8 * S) <= S // 20


def test_a_drifting_frame_does_not_move_a_robot_that_stands() -> None:
    t, o = _drive()
    x = np.cos(np.arange(t.size) * 1e-3) * 20.0  # the frame turns: the position creeps
    still = odometry_distance(t, x, np.zeros_like(x), np.zeros_like(x) + 1e-12)
    assert still[-1] > 0  # without a reported speed, positions are all there is
    v = np.where((t < 4 * S) | (t >= 6 * S), 0.5, 0.0)
    assert odometry_distance(t, x, np.zeros_like(x), v)[-1] == o[-1]
