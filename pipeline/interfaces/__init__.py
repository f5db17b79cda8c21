"""Interfaces: the command line (cli, args and the command groups in commands/), the SQL shell,
the Nav2 export and the HTML report."""

__all__ = ["args", "cli", "commands", "nav2", "report", "sql_check", "sql_shell"]
