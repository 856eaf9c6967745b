"""Experiments: sensor faults, running episodes (`runner`), `sims/run.py` (`run`), the resumable
modality-drop table (`table`, `python -m sims.experiments`), plots and the shared CLI checks.
Imports localization, nav, data and world; nothing in sims imports it."""

from sims.experiments.faults import NO_FAULTS, Faults, Modality, parse_drop
from sims.experiments.runner import EpisodeResult, EpisodeTask, run_episode, run_task
from sims.experiments.table import ExperimentRow, default_rows, main

__all__ = ["NO_FAULTS", "EpisodeResult", "EpisodeTask", "ExperimentRow", "Faults", "Modality",
           "default_rows", "main", "parse_drop", "run_episode", "run_task"]
