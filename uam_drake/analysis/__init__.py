"""Experiments, reports and benchmarks that reproduce and extend the paper."""
