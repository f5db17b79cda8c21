"""The stochastic grid testbed: maps, the environment, planners (A*, SA*), the protocol."""
