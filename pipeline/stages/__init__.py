"""The pipeline's stages, each a pure function from input tables to output tables (or files).

One module or subpackage per stage, named after what it produces. This package imports none of
them: a stage's code fingerprint is its own import closure (pipeline.wiring.fingerprint), and
importing one stage must not import the others.
"""

__all__ = ["bag", "ingest", "simulate", "simulate_bag", "train", "traversals", "viterbi"]
