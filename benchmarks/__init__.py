"""Benchmarks of gpdmp: each area writes its own results file under benchmarks/results/."""
