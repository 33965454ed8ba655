"""Experiments, reports and benchmarks that reproduce and extend the paper
(the top layer: the library never imports them)."""
