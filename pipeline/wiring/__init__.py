"""Wiring: the stage shells (shells) and the executors that run them, on one machine (run) or
a Dask cluster (cluster), on an object-store root (bucket, its per-trace task in remote), with
the code fingerprints (fingerprint) and the processed index (index) that keep a rerun
incremental. This package imports none of its modules."""

__all__ = ["bucket", "cluster", "fingerprint", "index", "remote", "run", "shells"]
