"""The training settings: ``sitcost train``'s options, each default written once, light to import.

They travel with the lookup they trained (pipeline.model.costs), so readers use what training
used; the command line takes its option defaults from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from pipeline.core.errors import LookupFileError

PRIORS = ("pooled", "flat")
# settings added after lookups were first stored, at the values that trained those lookups
BEFORE_THEM = {"cell_factors": False, "group_goal": True}


@dataclass(frozen=True)
class TrainingSettings:
    """How a lookup was trained (``sitcost train``'s options); stored with the lookup."""

    min_events: int = 25  # arcs with fewer traversal events get no tree of their own
    one_se: bool = False  # prune by the one-standard-error rule instead of the lowest CV error
    half_life_days: float | None = None  # age weight of events (None: all equal)
    seed: int = 0  # seed of the CV folds
    folds: int = 10  # cross-validation folds
    prior: str = "pooled"  # sparse arcs: "pooled" (group trees, shrunk) or "flat" (weight 1.0)
    cell_factors: bool = True  # pooled: an arc's factor also per group leaf, shrunk by its spread
    cell_alpha: float = 0.01  # level of the test that a group leaf's arcs differ (cell factors)
    group_goal: bool = False  # pooled: group trees split on the goal too (else held constant)

    def __post_init__(self) -> None:
        if self.prior not in PRIORS:
            raise LookupFileError(f"training prior {self.prior!r}: not one of {', '.join(PRIORS)}")
        if self.min_events < 1 or self.folds < 1:
            raise LookupFileError("training settings: min_events and folds must be >= 1")
        if not 0.0 <= self.cell_alpha <= 1.0:
            raise LookupFileError("training settings: cell_alpha must be in [0, 1]")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, doc: object, origin: str) -> TrainingSettings:
        """Settings from their JSON form (a key it lacks: BEFORE_THEM, else the default);
        LookupFileError naming ``origin`` if malformed."""
        if not isinstance(doc, dict) or set(doc) - set(cls.__dataclass_fields__):
            raise LookupFileError(f"{origin}: training settings must be an object of known keys")
        try:
            return cls(**{**BEFORE_THEM, **doc})
        except TypeError as exc:
            raise LookupFileError(f"{origin}: bad training settings ({exc})") from exc
