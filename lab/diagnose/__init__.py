"""Benchmarks and calibration of the diagnosis on generated recordings (results/diagnosis/)."""
