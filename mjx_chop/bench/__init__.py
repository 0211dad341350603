"""Benchmarks: throughput and compile time, reported as ratios measured in one run."""
