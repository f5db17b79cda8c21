"""The learning study as a whole: every part on one dataset, as one :class:`LearningReport`
(one entry of reports/learning.json)."""

from __future__ import annotations

import sys
import time
from dataclasses import replace

from pipeline.core.paths import DataPaths
from pipeline.model.datasets import Recipe
from pipeline.model.planner import MODES
from pipeline.stages.train import fit_all
from pipeline.studies.learning.accuracy import heldout_errors
from pipeline.studies.learning.benefit import learning_curve, loop_modes, planning_benefit
from pipeline.studies.learning.context import open_study
from pipeline.studies.learning.findings import dataset_summary, report_findings
from pipeline.studies.learning.report import FORMAT, LearningReport


def learning_report(
    dp: DataPaths,
    tasks: int = 1000,
    curve: tuple[int, ...] = (10, 25, 50, 75, 100, 150),
    seed: int = 0,
    jobs: int = 1,
    repeats: int = 2,
    model_tasks: int | None = None,
    folds: int | None = None,
    command: str = "",
    loop: tuple[Recipe, int, int, int] | None = None,
    curve_tasks: int | None = None,
) -> LearningReport:
    """Every figure of the learning study for the dataset at dp (see the package docstring).

    ``tasks`` x ``repeats`` simulated runs per planner; ``model_tasks`` (default 4 x tasks)
    routes priced under the true model; the learning curve simulates the first ``curve_tasks``
    (default: all) of the tasks. ``loop``: (recipe, start traces, rounds, runs per
    round) of the learning loop compared across planner modes. The lookup's own training settings
    (models/costs.parquet) are used throughout; ``folds`` overrides its CV folds (tests)."""
    t0 = time.perf_counter()
    model_tasks = 4 * tasks if model_tasks is None else model_tasks
    study = open_study(dp, tasks, model_tasks, repeats, seed, jobs)
    if folds is not None:
        study = replace(study, settings=replace(study.settings, folds=folds))
    s = study.settings
    trees = fit_all(study.training, one_se=s.one_se, seed=s.seed, folds=s.folds)
    print("findings and held-out errors...", file=sys.stderr, flush=True)
    findings = report_findings(study)
    held = heldout_errors(study.events, study.world, seed=seed, folds=s.folds, settings=s)
    print(f"planning benefit on {tasks} x {repeats} runs...", file=sys.stderr, flush=True)
    benefit = planning_benefit(study, trees)
    points = learning_curve(study, curve, tasks if curve_tasks is None else curve_tasks)
    modes = loop_modes(study, *loop[:1], tuple(MODES), *loop[1:]) if loop else []
    return {
        "format": FORMAT,
        "dataset": str(dp.root),
        "world": study.world.name,
        "training": s.to_json(),
        "summary": dataset_summary(dp, study.world, trees, s),
        "findings": findings,
        "situation_matters": held,
        "planning_benefit": benefit,
        "learning_curve": points,
        "loop_modes": modes,
        "command": command,
        "seconds": round(time.perf_counter() - t0, 1),
    }
