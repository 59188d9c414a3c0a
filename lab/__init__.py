"""The laboratory: studies, benchmarks of the diagnosis, report writers, sweeps and the tools that read training
runs. It uses the package (``fes_gym``, ``agents``); the package never imports it, and it is not installed with
it. Run from the repository's root: ``python -m lab.synthesis.report``, ``python -m lab.agents.curves ...``."""
