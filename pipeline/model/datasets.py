"""Dataset recipes: the runs that make up a dataset, each a trace id, a seed and a start time.

A recipe (YAML, in ``datasets/recipes/``) names a world, how many traces to simulate, a seed,
the first simulated day and the number of days, the time-of-day windows in which runs start
(weighted), and a noise scale applied to the world's noise model (for the simulator and for the
model the navigation module records). Run ``i`` depends only on the recipe's seed and ``i``, so
raising ``n_traces`` keeps every existing trace as it was (incremental datasets).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core import paths
from pipeline.core.errors import RecipeError, YamlError
from pipeline.core.yamlsafe import load_yaml

KEYS = {
    "name",
    "description",
    "world",
    "n_traces",
    "seed",
    "start_date",
    "days",
    "time_of_day",
    "noise_scale",
    "explore",
    "output",
    "bag_goals",
}
# what the simulator writes per run: a native trace, or a Nav2 robot's bag (stages/simulate_bag)
OUTPUTS = ("native", "rosbag2", "ros2-mcap")
# how a bag's legs get their goals (stages/simulate_bag.goal_messages): /goal_pose, the action
# goals a Nav2 program sends (NavigateToPose; nav2_route's ComputeAndTrackRoute), any of them
BAG_GOALS = ("goal_pose", "navigate_to_pose", "route_goal")
REQUIRED = ("name", "world", "n_traces", "seed", "start_date", "days")
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


@dataclass(frozen=True)
class Window:
    """Runs start between ``start_s`` and ``end_s`` seconds after midnight, chosen by weight."""

    start_s: int
    end_s: int
    weight: float


@dataclass(frozen=True)
class Recipe:
    name: str
    description: str
    world: str  # a world name (datasets/worlds/<name>.yaml) or a path to a world spec
    n_traces: int
    seed: int
    start_date: date
    days: int  # runs start on start_date .. start_date + days - 1
    windows: tuple[Window, ...]
    noise_scale: float  # multiplies the world's noise model (World.noise.scaled)
    explore: float  # sigma of the route noise of data collection (0: always shortest paths)
    origin: str  # the file the recipe was read from, for error messages
    output: str = "native"  # one of OUTPUTS
    bag_goals: tuple[str, ...] = ("goal_pose",)  # of BAG_GOALS: what a bag's goals are sent as


@dataclass(frozen=True)
class RunSpec:
    """Everything one simulated run needs: same spec, same trace bytes."""

    trace: str  # trace id, the file stem of its MCAP
    recipe: str
    world: str  # as accepted by pipeline.model.world.load_world
    seed: int
    start: datetime  # naive local wall-clock time of step 0 at the site (World.timezone)
    noise_scale: float = 1.0
    explore: float = 0.0  # route noise of the default planner (simulate.ExploringRoutes)
    stops: tuple[str, ...] | None = None  # a given task (start, goals...) instead of a drawn one
    output: str = "native"  # one of OUTPUTS: a native trace or a ROS 2 bag
    bag_goals: tuple[str, ...] = ("goal_pose",)  # of BAG_GOALS: a bag's goal topics

    def raw_name(self) -> str:
        """The name of its file (or rosbag2 folder) in a raw folder."""
        return self.trace if self.output == "rosbag2" else f"{self.trace}.mcap"


def load_recipe(name_or_path: str | Path) -> Recipe:
    """Load a recipe by name (from datasets/recipes/) or by path; RecipeError on bad input."""
    p = paths.spec_path(name_or_path, paths.RECIPES)
    try:
        text = p.read_text()
    except OSError as exc:
        raise RecipeError(f"{p}: cannot read recipe ({exc.strerror})") from exc
    return parse_recipe(text, str(p), base=p.parent)


def parse_recipe(text: str, origin: str = "<recipe>", base: Path | None = None) -> Recipe:
    """Parse and check a recipe's YAML text; a relative world path is taken from ``base``."""
    try:
        raw = load_yaml(text, origin)
    except YamlError as exc:
        raise RecipeError(str(exc)) from exc
    if not isinstance(raw, dict):
        raise RecipeError(f"{origin}: top level must be a mapping")
    unknown = sorted(set(raw) - KEYS)
    if unknown:
        raise RecipeError(f"{origin}: unknown keys {unknown} (known: {sorted(KEYS)})")
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise RecipeError(f"{origin}: missing keys {missing}")
    name = str(raw["name"])
    if not NAME_RE.match(name):
        raise RecipeError(f"{origin}: name {name!r} must be lower-case letters, digits, - or _")
    recipe = Recipe(
        name=name,
        description=str(raw.get("description", "")),
        world=_world_ref(raw["world"], origin, base),
        n_traces=_int(raw["n_traces"], "n_traces", origin, minimum=1),
        seed=_int(raw["seed"], "seed", origin, minimum=0),
        start_date=_date(raw["start_date"], origin),
        days=_int(raw["days"], "days", origin, minimum=1),
        windows=_windows(raw.get("time_of_day", [{"from": "00:00", "to": "24:00"}]), origin),
        noise_scale=_positive(raw.get("noise_scale", 1.0), "noise_scale", origin),
        explore=_nonnegative(raw.get("explore", 0.0), "explore", origin),
        origin=origin,
        output=_output(raw.get("output", "native"), origin),
        bag_goals=_bag_goals(raw.get("bag_goals", ["goal_pose"]), origin),
    )
    return recipe


def _output(v: Any, origin: str) -> str:
    if v not in OUTPUTS:
        raise RecipeError(f"{origin}: output must be one of {list(OUTPUTS)}, got {v!r}")
    return str(v)


def _bag_goals(v: Any, origin: str) -> tuple[str, ...]:
    if (
        not isinstance(v, list)
        or not v
        or any(g not in BAG_GOALS for g in v)
        or len(set(v)) < len(v)
    ):
        raise RecipeError(
            f"{origin}: bag_goals must be a non-empty list of distinct {list(BAG_GOALS)}, got {v!r}"
        )
    return tuple(str(g) for g in v)


def _int(v: Any, key: str, origin: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise RecipeError(f"{origin}: {key} must be an integer >= {minimum}, got {v!r}")
    return v


def _positive(v: Any, key: str, origin: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
        raise RecipeError(f"{origin}: {key} must be a positive number, got {v!r}")
    return float(v)


def _nonnegative(v: Any, key: str, origin: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError) as exc:
        raise RecipeError(f"{origin}: {key} must be a number >= 0, not {v!r}") from exc
    if not x >= 0:
        raise RecipeError(f"{origin}: {key} must be a number >= 0, not {v!r}")
    return x


def _date(v: Any, origin: str) -> date:
    if isinstance(v, datetime):
        return v.date()
    if isinstance(v, date):
        return v
    try:
        return date.fromisoformat(str(v))
    except ValueError as exc:
        raise RecipeError(f"{origin}: start_date {v!r} is not YYYY-MM-DD") from exc


def _world_ref(v: Any, origin: str, base: Path | None) -> str:
    """A world name must exist in datasets/worlds/; a path is resolved against the recipe's folder."""
    ref = str(v)
    p = Path(ref)
    if not p.suffix:
        where = paths.spec_path(ref, paths.WORLDS)
        if not where.is_file():
            raise RecipeError(f"{origin}: world {ref!r} not found ({where})")
        return ref
    if not p.is_absolute() and base is not None:
        p = base / p
    if not p.is_file():
        raise RecipeError(f"{origin}: world file {p} not found")
    return str(p)


def _hhmm(v: Any, where: str) -> int:
    try:
        h, m = str(v).split(":")
        sec = int(h) * 3600 + int(m) * 60
    except ValueError as exc:
        raise RecipeError(f"{where}: time {v!r} is not HH:MM") from exc
    if not 0 <= sec <= 86400:
        raise RecipeError(f"{where}: time {v!r} out of 00:00-24:00")
    return sec


def _windows(raw: Any, origin: str) -> tuple[Window, ...]:
    if not isinstance(raw, list) or not raw:
        raise RecipeError(
            f"{origin}: time_of_day must be a non-empty list of "
            "{from: HH:MM, to: HH:MM, weight: w}"
        )
    out = []
    for i, w in enumerate(raw):
        where = f"{origin}: time_of_day[{i}]"
        if not isinstance(w, dict) or set(w) - {"from", "to", "weight"}:
            raise RecipeError(f"{where}: must be a mapping with from, to and optional weight")
        start, end = _hhmm(w.get("from", "00:00"), where), _hhmm(w.get("to", "24:00"), where)
        if start >= end:
            raise RecipeError(f"{where}: from {w.get('from')} is not before to {w.get('to')}")
        out.append(Window(start, end, _positive(w.get("weight", 1.0), "weight", where)))
    return tuple(out)


def run_spec(recipe: Recipe, i: int) -> RunSpec:
    """Run ``i`` of a recipe: its start day and time and its seed come from (recipe seed, i)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([recipe.seed, i])))
    day = int(rng.integers(recipe.days))
    weights = np.array([w.weight for w in recipe.windows])
    window = recipe.windows[int(rng.choice(len(weights), p=weights / weights.sum()))]
    second = int(rng.integers(window.start_s, window.end_s))
    start = datetime.combine(recipe.start_date, datetime.min.time()) + timedelta(
        days=day, seconds=second
    )
    return RunSpec(
        trace=run_name(recipe, i),
        recipe=recipe.name,
        world=recipe.world,
        seed=int(rng.integers(2**62)),
        start=start,
        noise_scale=recipe.noise_scale,
        explore=recipe.explore,
        output=recipe.output,
        bag_goals=recipe.bag_goals,
    )


def run_name(recipe: Recipe, i: int) -> str:
    """Run i of a recipe by name: the trace id (file stem) its simulated trace gets."""
    return f"{recipe.name}-{i:04d}"


def runs(recipe: Recipe) -> list[RunSpec]:
    """Every run of a recipe, in trace-id order."""
    return [run_spec(recipe, i) for i in range(recipe.n_traces)]


def trace_ids(recipe: Recipe) -> list[str]:
    """The trace ids of a recipe (file stems of its MCAP files), in order."""
    return [run_name(recipe, i) for i in range(recipe.n_traces)]
