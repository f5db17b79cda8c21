"""Wiring: the stage shells (shells) and the executors that run them, on one machine (run) or
a Dask cluster (cluster), with the code fingerprints (fingerprint) and the processed index
(index) that keep a rerun incremental. This package imports none of its modules."""

__all__ = ["cluster", "fingerprint", "index", "run", "shells"]
