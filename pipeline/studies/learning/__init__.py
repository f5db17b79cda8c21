"""What the learned costs are worth, measured: the figures of reports/learning.json.

- findings: the schedule as learned, the paper's checks on the exposition world and its
  section 6.1 figures beside ours;
- accuracy: held-out traversals predicted by the trees against a per-arc mean and a per-arc
  hour-of-week mean;
- benefit: tasks spread over the week as the robot's runs are, planned with default costs, the
  baselines, the learned lookup and an oracle that knows the true schedule (truth), simulated
  (tasks) and priced under the true model, each planner's share of the oracle's improvement
  with a 95% bootstrap interval over tasks (stats); the learning curve; the loop per mode;
- study: the whole, :func:`learning_report`; report: its JSON layout.
"""

from pipeline.studies.learning.findings import corridor_day, first_weekday
from pipeline.studies.learning.report import (
    FORMAT,
    NEGLIGIBLE_GAIN,
    BenefitTable,
    CurvePoint,
    Gain,
    LearningReport,
    LoopPoint,
    PlannerRow,
    PlanningBenefit,
    Saved,
    Share,
    parse_report,
)
from pipeline.studies.learning.study import learning_report

__all__ = [
    "FORMAT",
    "NEGLIGIBLE_GAIN",
    "BenefitTable",
    "CurvePoint",
    "Gain",
    "LearningReport",
    "LoopPoint",
    "PlannerRow",
    "PlanningBenefit",
    "Saved",
    "Share",
    "corridor_day",
    "first_weekday",
    "learning_report",
    "parse_report",
]
