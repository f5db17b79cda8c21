"""The ``sitcost`` commands, one module per group, each with ``register(sub)``.

``register`` adds the group's commands to the subparsers ``sub``: a parser with its help line
now, and through ``set_defaults`` its ``fn`` (the run function), ``add_options`` (adds the
options, called by the CLI only for the command given, so that one command's option defaults
cost the others nothing) and ``reads_data`` (the data root must exist). A run function imports
the modules it calls; a group module imports only argparse-level helpers.
"""

__all__ = ["data", "learn", "nav2", "process", "report", "sql", "study", "world"]
