"""Evaluation, reports, learning curves, sweeps and checks of the trained controllers (evaluate.py, results/)."""
