"""The parallel layer: which processes a run has (`comm`: MPI's world or one serial rank)."""
