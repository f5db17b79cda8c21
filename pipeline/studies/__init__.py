"""Studies that measure: recovery accuracy (evaluate), what learned costs are worth (learning),
the learning loop (loop). Each is imported on its own: the package imports none of them."""

__all__ = ["evaluate", "learning", "loop"]
