"""Writing a simulated run as an MCAP execution trace."""

from __future__ import annotations

import sys
from pathlib import Path

from pipeline.formats import foxglove
from pipeline.formats.trace import TOPICS, TraceWriter
from pipeline.model.datasets import RunSpec
from pipeline.stages.simulate.messages import step_messages, viz_messages
from pipeline.stages.simulate.routes import RoutePlanner
from pipeline.stages.simulate.run import SimulatedRun, simulate_run

TRACE_TOPICS = (*TOPICS, *foxglove.WELL_KNOWN)  # what a simulated trace carries


def write_trace(sim: SimulatedRun, out_dir: Path) -> Path:
    """Write a simulated run to ``out_dir/<trace>.mcap`` atomically; returns its path."""
    path = Path(out_dir) / f"{sim.run.trace}.mcap"
    with TraceWriter(path, sim.meta, sim.model.world.source, TRACE_TOPICS) as w:
        w.message(
            "/viz/map",
            sim.meta.start_ns,
            foxglove.scene_update(sim.model.world, sim.meta.start_ns, sim.map_weights),
        )
        mode = -1
        for st in sim.steps:
            for topic, msg in step_messages(st, sim.run, sim.speed_cm_s, sim.model):
                w.message(topic, st.t_ns, msg)
            for topic, msg in viz_messages(st, sim.model, mode):
                w.message(topic, st.t_ns, msg)
            mode = foxglove.belief_states(st.states, st.probs)[0]
    return path


def simulate_trace(
    run: RunSpec, out_dir: Path, plan_route: RoutePlanner | None = None, progress: bool = False
) -> Path:
    """Simulate one run and write ``out_dir/<trace>.mcap`` atomically; returns its path.

    ``plan_route(world, start_node, goal_node, when) -> arc ids`` plans each leg
    (default: default_route, the planner with default costs). Same run spec and planner ->
    byte-identical file. With ``progress``, one line per trace goes to stderr.
    """
    sim = simulate_run(run, plan_route)
    path = write_trace(sim, out_dir)
    if progress:
        x = sim.meta.extra
        print(
            f"simulate {run.trace}: {x['n_steps']} steps, legs {x['legs_reached']}/"
            f"{x['n_legs']}, {x['duration_s']} s simulated",
            file=sys.stderr,
        )
    return path
