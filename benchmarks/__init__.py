"""Benchmarks: each module prints a table and can run alone (``python -m benchmarks.NAME``);
``python -m benchmarks`` runs them all, prints one table and writes
``benchmarks/results/latest.json``."""
