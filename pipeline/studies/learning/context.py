"""What every part of the study reads, loaded once: the dataset, its lookup, events, truth
and tasks."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import date

import polars as pl

from pipeline.core.paths import DataPaths
from pipeline.formats import db
from pipeline.formats.catalog import dataset_world
from pipeline.model import clock
from pipeline.model.costs import CostLookup, TrainingSettings
from pipeline.model.world import World
from pipeline.studies.evaluate import truth_rows
from pipeline.studies.learning.tasks import RunKey, Task, benefit_tasks
from pipeline.studies.learning.truth import OraclePlanner, true_model


@dataclass(frozen=True)
class Study:
    """What every part of the report reads: the dataset, its world, events, truth and tasks."""

    dp: DataPaths
    world: World
    lookup: CostLookup
    settings: TrainingSettings
    events: pl.DataFrame  # sql/training_set.sql with min_events 1: every arc's traversals
    training: pl.DataFrame  # the arcs with trees
    oracle: OraclePlanner
    sim_tasks: list[Task]
    model_tasks: list[Task]
    repeats: int
    seed: int
    jobs: int
    first_day: date
    speed_cm_s: float
    runs: dict[RunKey, float] = field(default_factory=dict)  # simulated runs, shared (measure)


def open_study(
    dp: DataPaths, tasks: int, model_tasks: int, repeats: int, seed: int, jobs: int
) -> Study:
    """Load the dataset, its lookup and truth, and draw the tasks."""
    world = dataset_world(dp)
    lookup = CostLookup.load(dp.costs)
    settings = lookup.settings or TrainingSettings()
    events = db.query(dp, "training_set", min_events=1, half_life_days=settings.half_life_days)
    training = events.filter(pl.len().over("arc") >= settings.min_events)
    facts = db.query(dp, "dataset_facts")
    first = clock.local_datetime(int(facts["first_ns"][0]), world.timezone).date()
    starts = [
        clock.local_datetime(ns, world.timezone)
        for ns in db.query(dp, "robot_starts")["start_ns"].to_list()
    ]
    sim_tasks = benefit_tasks(world, tasks, first, seed, repeats, starts)
    return Study(
        dp=dp,
        world=world,
        lookup=lookup,
        settings=settings,
        events=events,
        training=training,
        oracle=OraclePlanner(world, true_model(world, truth_rows(dp), str(dp.root))),
        sim_tasks=sim_tasks,
        model_tasks=benefit_tasks(world, model_tasks, first, seed, 1, starts),
        repeats=repeats,
        seed=seed,
        jobs=jobs,
        first_day=first,
        speed_cm_s=float(facts["mean_speed_cm_s"][0]),
    )
