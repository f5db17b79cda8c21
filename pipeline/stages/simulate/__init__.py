"""Stage 0, simulate: the simulated robot runs tasks in a world and writes execution traces.

The navigation module never sees the true state: it keeps a belief over Markov states, follows
each leg's route by a belief-weighted vote (``pilot``) and logs belief, action, observation and
situation; the world (``environment``) draws the true state from the same model, and the run
loop (``run``) ties them together. ``messages`` and ``trace`` turn a run into an MCAP trace.
"""

from pipeline.stages.simulate.environment import (
    Environment,
    random_obstacles,
    run_draws,
    sampled_obs,
    sampled_state,
    task_stops,
)
from pipeline.stages.simulate.messages import step_messages, viz_messages
from pipeline.stages.simulate.pilot import (
    desired_headings,
    kinematics,
    sparse_belief,
    updated_belief,
)
from pipeline.stages.simulate.routes import (
    ExploringRoutes,
    RouteError,
    RoutePlanner,
    default_route,
    route_nodes,
)
from pipeline.stages.simulate.run import SimulatedRun, run_model, simulate_run
from pipeline.stages.simulate.trace import simulate_trace, write_trace

__all__ = [
    "Environment",
    "ExploringRoutes",
    "RouteError",
    "RoutePlanner",
    "SimulatedRun",
    "default_route",
    "desired_headings",
    "kinematics",
    "random_obstacles",
    "route_nodes",
    "run_draws",
    "run_model",
    "sampled_obs",
    "sampled_state",
    "simulate_run",
    "simulate_trace",
    "sparse_belief",
    "step_messages",
    "task_stops",
    "updated_belief",
    "viz_messages",
    "write_trace",
]
