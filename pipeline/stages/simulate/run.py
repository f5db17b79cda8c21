"""The run loop: one simulated run, step by step, in memory, with its trace metadata.

Step semantics (a contract of the later stages):
- Step 0 is a "stop" at the start: b_0 = normalise(uniform over the start cell's 4 headings x
  obs_lik[:, o_0]); the true heading is drawn at random.
- Step k >= 1: the module picks a_k from b_{k-1}; the true state moves `s_k ~ trans[a_k][s_{k-1}]`;
  o_k is drawn from obs_lik[s_k]; b_k = normalise(obs_lik[:, o_k] * trans[a_k].T @ b_{k-1}).
- Times: t_0 = the run's start, a local wall time at the site (World.timezone) converted to Unix
  UTC ns (model/clock.py); schedules are evaluated at the local time of each instant.
- t_k = t_{k-1} + duration of step k: forward 100 x step_m / speed s x slowdown x jitter, turn
  turn_s x (degrees turned / 90) x jitter, stop stop_s (jitter lognormal, sigma 0.1); step_m
  (the link ahead) and the turn's angle are those of s_{k-1}, 1 m and 90 degrees on a grid
  world. The slowdown is that of the cell the robot truly leaves (s_{k-1}) at t_{k-1}; ``/truth/pose`` step k reports that same factor.
- Cell slowdown: interior cell of arc a = the *product* of the active schedule rules whose area
  holds a and of a's random obstacle; node cell = the minimum over the arcs meeting there.
- ``prior_arc`` at step k: the last route arc whose end node the most likely state of b_k has
  reached (route progress only moves forward); it carries over from the previous leg, so it is
  -1 only before the first arc of the first leg is completed.
- A leg ends on a "stop" with belief mass >= 0.5 on the goal cell; a leg that takes more than
  6 x its route length (m) + 50 steps fails and ends the run (metadata ``outcome``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime

import numpy as np
import orjson

from pipeline.formats.trace import TraceMeta
from pipeline.model import clock
from pipeline.model.datasets import RunSpec
from pipeline.model.pomdp import (
    LEFT,
    STOP,
    Model,
    compile_world,
)
from pipeline.model.world import load_world
from pipeline.stages.simulate.environment import (
    Environment,
    run_draws,
    sampled_obs,
    sampled_state,
    step_duration,
    task_stops,
)
from pipeline.stages.simulate.pilot import (
    Pilot,
    desired_headings,
    kinematics,
    sparse_belief,
    state_votes,
    updated_belief,
)
from pipeline.stages.simulate.routes import (
    ExploringRoutes,
    RoutePlanner,
    default_route,
    route_nodes,
)


@dataclass(frozen=True)
class Leg:
    """One leg of the task as the navigation module follows it."""

    index: int
    goal: str
    goal_cell: int
    route: list[int]
    nodes: list[str]  # the route's nodes, start first
    votes_of: np.ndarray  # (S,) what each state votes for (an action code or AROUND)
    cap: int  # step budget: 6 x route length (m) + 50


@dataclass(frozen=True)
class Step:
    """One logged step: what the module did and believed, and the truth."""

    k: int
    t_ns: int
    action: int
    obs: int
    states: list[int]
    probs: list[float]
    leg: Leg
    prior_arc: int
    duration_s: float
    true_state: int
    slowdown: float
    step_m: float = 1.0  # metres a forward step of this step's action was meant to cover


@dataclass
class Outcome:
    """How the run went, filled in as it goes (for the trace metadata)."""

    legs_reached: int = 0
    n_steps: int = 0
    failed_leg: int = -1


def _make_leg(
    model: Model, index: int, start: str, goal: str, when: datetime, plan_route: RoutePlanner
) -> Leg:
    route = [int(a) for a in plan_route(model.world, start, goal, when)]
    nodes = route_nodes(model.world, start, goal, route)
    goal_cell = model.node_cell[goal]
    votes = state_votes(model, desired_headings(model, route, goal_cell), goal_cell)
    length = sum(model.world.arcs[a].length for a in route)
    return Leg(index, goal, goal_cell, route, nodes, votes, cap=int(6 * length + 50))


def _completed_arc(leg: Leg, model: Model, belief: np.ndarray, progress: int) -> int:
    """Route progress: index of the furthest route node reached by the most likely state's cell."""
    cell = int(model.state_cell[int(np.argmax(belief))])
    node = model.cell_node[cell]
    if node < 0:
        return progress
    nid = model.node_ids[int(node)]
    for j in range(progress + 1, len(leg.nodes)):
        if leg.nodes[j] == nid:
            return j
    return progress


def _run_steps(
    model: Model,
    run: RunSpec,
    rng: np.random.Generator,
    stops: list[str],
    speed: float,
    env: Environment,
    plan_route: RoutePlanner,
    outcome: Outcome,
) -> Iterator[Step]:
    """Simulate a run step by step (see the module docstring for the semantics)."""
    world, kin = model.world, kinematics(model)
    e = model.noise.sensor_false
    tz = world.timezone
    start_ns = clock.utc_ns(run.start, tz)
    # step 0: the robot is told its start cell, not its heading
    start_cell = model.node_cell[stops[0]]
    first, n_head = model.state(start_cell, 0), model.n_headings(start_cell)
    s = first + int(rng.integers(n_head))
    obs = sampled_obs(int(model.true_obs[s]), e, rng.random(3))
    prior = np.zeros(model.n_states)
    prior[first : first + n_head] = 1.0 / n_head
    post = prior * model.obs_lik[:, obs]
    belief = post / post.sum()
    leg = _make_leg(model, 0, stops[0], stops[1], run.start, plan_route)
    t_ns, prior_arc, progress, leg_steps = start_ns, -1, 0, 0
    slow0 = float(env.cell_slowdowns(run.start)[start_cell])
    yield Step(0, t_ns, STOP, obs, *sparse_belief(belief), leg, prior_arc, 0.0, s, slow0)
    k, pilot = 0, Pilot()
    while True:
        k += 1
        leg_steps += 1
        action = pilot.action(k, leg.votes_of, belief, obs)
        now = clock.local_datetime(t_ns, tz)
        slow = float(env.cell_slowdowns(now)[int(model.state_cell[s])])
        step_m = float(model.step_m[s])
        turn = float(model.turn_deg[s, 0 if action == LEFT else 1]) / 90.0
        s = sampled_state(kin, model, action, s, float(rng.random()))
        obs = sampled_obs(int(model.true_obs[s]), e, rng.random(3))
        belief = updated_belief(kin, model, belief, action, obs)
        dur = step_duration(
            action, speed, slow, world.robot.turn_s, world.robot.stop_s, rng, step_m, turn
        )
        t_ns += round(dur * 1e9)
        new_progress = _completed_arc(leg, model, belief, progress)
        if new_progress > progress:
            progress, prior_arc = new_progress, leg.route[new_progress - 1]
        yield Step(
            k, t_ns, action, obs, *sparse_belief(belief), leg, prior_arc, dur, s, slow, step_m
        )
        outcome.n_steps = k + 1
        goal = model.state(leg.goal_cell, 0)
        at_goal = float(belief[goal : goal + model.n_headings(leg.goal_cell)].sum()) >= 0.5
        if action == STOP and at_goal:
            outcome.legs_reached += 1
            if leg.index + 2 >= len(stops):
                return
            when = clock.local_datetime(t_ns, tz)
            leg = _make_leg(model, leg.index + 1, leg.goal, stops[leg.index + 2], when, plan_route)
            progress, leg_steps = 0, 0
        elif leg_steps >= leg.cap:
            outcome.failed_leg = leg.index
            return


def run_model(run: RunSpec) -> Model:
    """The POMDP of the run's world under the run's noise (the world's, scaled)."""
    world = load_world(run.world)
    noise = world.noise if run.noise_scale == 1.0 else world.noise.scaled(run.noise_scale)
    return compile_world(world, noise)


@dataclass(frozen=True)
class SimulatedRun:
    """A run simulated in memory: its steps and the trace metadata, ready to write."""

    run: RunSpec
    model: Model
    speed_cm_s: float
    steps: list[Step]
    meta: TraceMeta
    map_weights: dict[int, float] | None = None  # arc weights the map is coloured by, if learned


def simulate_run(run: RunSpec, plan_route: RoutePlanner | None = None) -> SimulatedRun:
    """Simulate one run in memory (the file's metadata record comes first but holds the outcome,
    so the whole run is simulated before anything is written)."""
    planner: RoutePlanner = plan_route or (
        ExploringRoutes(run.explore, run.seed) if run.explore > 0 else default_route
    )
    model = run_model(run)
    world = model.world
    # the per-run draws, in this order: speed, random obstacles, task, then the steps
    rng = np.random.Generator(np.random.PCG64(run.seed))
    draws = run_draws(world, rng)
    speed = draws.speed_cm_s
    env = Environment(world, model, draws.obstacles)
    stops = task_stops(world, rng, run.start)  # drawn even when given: same later draws
    if run.stops is not None:
        stops = list(run.stops)
    outcome = Outcome()
    steps = list(_run_steps(model, run, rng, stops, speed, env, planner, outcome))
    start_ns = clock.utc_ns(run.start, world.timezone)
    extra = _extra(run, planner, speed, env, stops)
    extra.update(
        {
            "legs_reached": str(outcome.legs_reached),
            "n_steps": str(len(steps)),
            "outcome": "all legs reached"
            if outcome.failed_leg < 0
            else f"step cap on leg {outcome.failed_leg}",
            "duration_s": f"{(steps[-1].t_ns - start_ns) / 1e9:.3f}",
        }
    )
    meta = TraceMeta(
        trace=run.trace,
        kind="robot",
        world=world.name,
        world_hash=world.hash,
        model_hash=model.hash,
        seed=run.seed,
        start_ns=start_ns,
        noise={
            "sensor_false": model.noise.sensor_false,
            "advance": list(model.noise.advance),
            "turn_fail": model.noise.turn_fail,
        },
        extra=extra,
        timezone=world.timezone,
    )
    weights = _learned_weights(planner, run.start, stops[1])
    return SimulatedRun(run, model, speed, steps, meta, weights)


def _learned_weights(planner: RoutePlanner, when: datetime, goal: str) -> dict[int, float] | None:
    """The arc weights of the situation at the start, when the planner is a learned one's
    ``plan_route`` (a bound method of an object with a ``lookup`` and ``situation_weights``)."""
    owner = getattr(planner, "__self__", None)
    if owner is None or getattr(owner, "lookup", None) is None:
        return None
    weights, _ = owner.situation_weights(when, goal, -1)
    return {int(a): float(w) for a, w in weights.items()}


def _extra(
    run: RunSpec, planner: RoutePlanner, speed: float, env: Environment, stops: list[str]
) -> dict[str, str]:
    return {
        "recipe": run.recipe,
        "noise_scale": repr(run.noise_scale),
        "start": run.start.isoformat(),
        "commanded_speed_cm_s": repr(speed),
        "stops": ",".join(stops),
        "n_legs": str(len(stops) - 1),
        "obstacles": orjson.dumps({str(a): s for a, s in env.obstacles.items()}).decode(),
        "planner": getattr(planner, "__qualname__", type(planner).__name__),
    }
