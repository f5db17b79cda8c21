"""The messages a simulated step logs: the trace channels and the Foxglove views."""

from __future__ import annotations

from pipeline.formats import foxglove
from pipeline.model import clock
from pipeline.model.datasets import RunSpec
from pipeline.model.pomdp import (
    ACTIONS,
    FEATURES,
    FORWARD,
    Model,
)
from pipeline.stages.simulate.run import Step


def step_messages(
    step: Step, run: RunSpec, speed: float, model: Model
) -> list[tuple[str, dict[str, object]]]:
    """The messages of one step, by topic (all logged at the step's time)."""
    k = step.k
    obs = step.obs
    cell = int(model.state_cell[step.true_state])
    measured = 100.0 * step.step_m / step.duration_s if step.action == FORWARD else 0.0
    return [
        ("/nav/action", {"step": k, "action": ACTIONS[step.action]}),
        (
            "/nav/observation",
            {
                "step": k,
                "left": FEATURES[obs // 9],
                "front": FEATURES[(obs // 3) % 3],
                "right": FEATURES[obs % 3],
            },
        ),
        ("/nav/belief", {"step": k, "states": step.states, "probs": step.probs}),
        (
            "/nav/situation",
            {
                "step": k,
                "time": clock.local_iso(step.t_ns, model.world.timezone),
                "commanded_speed_cm_s": speed,
                "measured_speed_cm_s": round(measured, 3),
                "goal": step.leg.goal,
                "leg": step.leg.index,
                "route": step.leg.route,
                "prior_arc": step.prior_arc,
            },
        ),
        (
            "/truth/pose",
            {
                "step": k,
                "state": step.true_state,
                "cell": cell,
                "heading": int(model.state_heading[step.true_state]),
                "x": float(model.cell_xy[cell, 0]),
                "y": float(model.cell_xy[cell, 1]),
                "slowdown": round(step.slowdown, 4),
            },
        ),
    ]


def _xyh(model: Model, state: int) -> tuple[float, float, float]:
    return model.state_pose(state)  # x m, y m, yaw rad: any angle on an imported site


def viz_messages(
    step: Step, model: Model, mode_before: int = -1
) -> list[tuple[str, dict[str, object]]]:
    """The step's Foxglove messages: belief poses, true pose, and the believed frame
    ``base_link`` when the belief's most likely state differs from ``mode_before`` (a frame
    holds until the next transform, so an unchanged one costs nothing to leave out)."""
    drawn = foxglove.belief_states(step.states, step.probs)
    out: list[tuple[str, dict[str, object]]] = []
    if drawn[0] != mode_before:
        out.append(("/viz/tf", foxglove.frame_transforms(step.t_ns, *_xyh(model, drawn[0]))))
    out.append(("/viz/belief", foxglove.poses_in_frame(step.t_ns, [_xyh(model, s) for s in drawn])))
    out.append(
        ("/viz/truth_pose", foxglove.pose_in_frame(step.t_ns, *_xyh(model, step.true_state)))
    )
    return out
