"""Run folders: the saved config, checkpoints (safetensors + JSON), and finding the run in a folder;
the helpers every run uses (threads, seeds, its latest state)."""

from pixelpilot.runs.checkpoints import load_counters, load_state
from pixelpilot.runs.start import auto_threads, seed_everything

__all__ = ["auto_threads", "load_counters", "load_state", "seed_everything"]
