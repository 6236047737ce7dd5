"""Dreams (paper 001): a diffusion model of the frames the agent saw, and the parser that turns its
samples into playable navigation layouts."""

from pixelpilot.dreams.diffusion import DiffusionConfig, DreamModel
from pixelpilot.dreams.parse import (
           REASONS,
           ParseResult,
           count_reasons,
           parse_batch,
           parse_frame,
           parse_frames,
)

__all__ = ["REASONS", "DiffusionConfig", "DreamModel", "ParseResult", "count_reasons", "parse_batch",
           "parse_frame", "parse_frames"]
