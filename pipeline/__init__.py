"""sitcost: learn situation-dependent arc costs from a robot's uncertain execution logs."""

__version__ = "0.1.0"
