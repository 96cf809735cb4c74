"""Experiment: the simulated protocol and its paired sweeps, on processes or Dask.

The configuration (:mod:`.config`), one simulated episode (:mod:`.episode`), sweeps
(:mod:`.sweep`) with their files on disk (:mod:`.storage`), and identification over a
library of objects (:mod:`.identify`). The sensors that execute the touches are
:mod:`activetouch.sensors`; the report that reads the results back is
:mod:`activetouch.report`.
"""

from __future__ import annotations

from .config import ExperimentConfig
from .episode import run_episode
from .sweep import run_experiment

__all__ = ["ExperimentConfig", "run_episode", "run_experiment"]
