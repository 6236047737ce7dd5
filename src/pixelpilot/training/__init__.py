"""Training: the run loop (loop.py) for DQN and, registered beside it, PQN's (pqn.py); hooks, the
collector and the shared collect-and-learn step."""

from pixelpilot.training import loop, pqn  # noqa: F401  (pqn registers its trainer in loop.TRAINERS)
