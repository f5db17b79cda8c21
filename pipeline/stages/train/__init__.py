"""Stage 4, train: one pruned regression tree per arc (paper section 4), exported as the lookup.

``trees`` grows and prunes an arc's tree, ``leaves`` turns it into the lookup's leaf rows and
its tree file, ``extents`` says where each node answers, ``pooling`` shrinks every arc toward
its group's tree, and ``lookup`` fits a dataset's lookup: ``train_all`` returns what a training
run writes (pipeline.wiring.shells.train_stage writes it).
"""

from pipeline.model.costs import TrainingSettings
from pipeline.stages.train.extents import extent_rows
from pipeline.stages.train.leaves import in_row, leaf_rows, tree_doc
from pipeline.stages.train.lookup import (
    Trained,
    TrainOutput,
    TrainResult,
    TrainSummary,
    fit_lookup,
    train_all,
)
from pipeline.stages.train.pooling import ARC_SPECIFIC, GroupPrior, group_priors
from pipeline.stages.train.trees import (
    CVCurve,
    FittedTree,
    category_orders,
    chosen_index,
    fit_all,
    fit_arc_tree,
    heldout_mse,
    subtree_leaves,
)

__all__ = [
    "ARC_SPECIFIC",
    "CVCurve",
    "FittedTree",
    "GroupPrior",
    "TrainOutput",
    "TrainResult",
    "TrainSummary",
    "Trained",
    "TrainingSettings",
    "category_orders",
    "chosen_index",
    "extent_rows",
    "fit_all",
    "fit_arc_tree",
    "fit_lookup",
    "group_priors",
    "heldout_mse",
    "in_row",
    "leaf_rows",
    "subtree_leaves",
    "train_all",
    "tree_doc",
]
