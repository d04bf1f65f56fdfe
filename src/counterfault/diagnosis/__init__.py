"""Fault diagnosis: which faults the sensors can detect and tell apart, structurally and
for one experiment (isolability), for diagnosis to prune its hypotheses with."""
