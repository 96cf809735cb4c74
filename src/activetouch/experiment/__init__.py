"""Experiment: the simulated protocol, paired sweeps on processes or Dask, metrics, report, benchmarks."""

from __future__ import annotations

from .sensor import SimulatedSensor
from .sweep import ExperimentConfig, run_episode, run_experiment

__all__ = ["ExperimentConfig", "SimulatedSensor", "run_episode", "run_experiment"]
