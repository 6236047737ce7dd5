"""pixelpilot: train, evaluate and stress-test deep Q-learning agents that act from camera pixels."""

__version__ = "0.1.0"
