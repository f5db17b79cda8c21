"""Recovery of a bag's traversals on its own arc-position model, and recovery health.

The package imports only ``method`` (which recovery a trace gets) so that a stage asking that
does not import the bag reader; the recovery itself is in ``stage``, ``events`` and below.
"""

from pipeline.stages.recover.method import METHODS, recovery_method

__all__ = ["METHODS", "recovery_method"]
