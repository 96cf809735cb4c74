"""Experiment: the simulated protocol, paired sweeps on processes or Dask, metrics, report, benchmarks."""

from __future__ import annotations

from .config import ExperimentConfig
from .episode import run_episode
from .sensor import SimulatedSensor
from .sweep import run_experiment

__all__ = ["ExperimentConfig", "SimulatedSensor", "run_episode", "run_experiment"]
