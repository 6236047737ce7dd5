"""pixelpilot: train, evaluate and stress-test deep Q-learning agents that act from camera pixels."""

# Registers the pixelpilot/* gymnasium ids (string entry points: nothing heavy is imported).
import pixelpilot.worlds  # noqa: F401

__version__ = "0.1.0"
