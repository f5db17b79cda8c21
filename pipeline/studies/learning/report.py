"""The learning report's JSON layout (reports/learning.json): its parts as TypedDicts."""

from __future__ import annotations

from typing import Any, NotRequired, TypedDict, cast

from pipeline.core.errors import SitcostError

FORMAT = "sitcost-learning/4"


class Share(TypedDict):
    """A share of the oracle's improvement and its 95% bootstrap interval (None: no gain)."""

    share: float | None
    ci95: list[float] | None


class Gain(TypedDict):
    """The oracle's mean improvement over default costs (seconds per task), its 95% bootstrap
    interval and its fraction of the default trip; ``resolved``: the interval lies above 0 and
    the gain is at least NEGLIGIBLE_GAIN of the trip (else every share is a ratio of noise)."""

    seconds: float
    ci95: list[float]
    of_trip: float
    resolved: bool


# Under the true model there is no run noise, so 6 ms of a 62 s trip (the depot) is "significant";
# a thousandth of a trip (60 ms a minute) changes no route choice worth a share.
NEGLIGIBLE_GAIN = 1e-3


class Saved(TypedDict):
    """Mean seconds saved per task against default costs (negative: slower) and its 95%
    bootstrap interval over tasks."""

    seconds: float
    ci95: list[float]


class PlannerRow(TypedDict):
    planner: str
    mean_travel_s: float
    share: Share
    saved: NotRequired[Saved]  # (reports written before it have none)


class BenefitTable(TypedDict):
    """One measure of every planner: ``simulation`` (simulated runs) or ``true_model``."""

    measure: str
    tasks: int
    runs_per_task: int
    oracle_gain: Gain
    rows: list[PlannerRow]
    rerouted: NotRequired[dict[str, int]]  # per planner, tasks routed otherwise than default


class SituationRow(TypedDict):
    situation: str
    runs: int
    mean_travel_s: dict[str, float]


class Adjustment(TypedDict):
    """How the regression-adjusted simulation figures were estimated (see adjusted_rows)."""

    estimator: str
    beta: float  # the pooled regression slope of travel time on the control's deviation
    correlation: float  # of travel time and the control's deviation, within planners


class PlanningBenefit(TypedDict):
    simulation: BenefitTable
    simulation_adjusted: BenefitTable  # the same runs, regression-adjusted (adjusted_rows)
    adjustment: Adjustment
    true_model: BenefitTable
    by_situation: list[SituationRow]
    situation_dependent_share: Share  # learned over arc_mean, of oracle over arc_mean (sim)


class CurvePoint(TypedDict):
    traces: int
    arcs_with_trees: int
    arcs_pooled: int
    simulation: list[PlannerRow]
    simulation_adjusted: list[PlannerRow]
    true_model: list[PlannerRow]


class Summary(TypedDict):
    paper: dict[str, float]
    ours: dict[str, float]


class LoopPoint(TypedDict):
    """The learning loop in one planner mode: after a round, the mean-mode planner's share."""

    mode: str
    round: int
    traces: int
    arcs_with_trees: int
    true_model: Share


class LearningReport(TypedDict):
    format: str
    dataset: str
    world: str
    training: dict[str, Any]  # the TrainingSettings of the lookup measured
    summary: Summary
    findings: dict[str, Any]
    situation_matters: dict[str, Any]
    planning_benefit: PlanningBenefit
    learning_curve: list[CurvePoint]
    loop_modes: list[LoopPoint]  # empty unless asked for (``--loop-recipe``)
    command: str
    seconds: float


def parse_report(doc: object, origin: str) -> LearningReport:
    """A learning.json entry as a LearningReport; SitcostError naming what is wrong."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SitcostError(f"{origin}: not a {FORMAT} learning report (rerun `make learning`)")
    missing = [k for k in LearningReport.__annotations__ if k not in doc]
    if missing:
        raise SitcostError(f"{origin}: learning report without {', '.join(missing)}")
    return cast(LearningReport, doc)
