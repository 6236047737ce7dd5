"""Training: ``train`` (loop.py) runs the loop ``agent.algo`` names (:data:`~pixelpilot.training.loop.LOOPS`):
``train_dqn`` (dqn.py) or ``train_pqn`` (pqn.py), both calling one run's services (services.py);
hooks, the collector and DQN's step pieces (step.py) beside them."""

from pixelpilot.training.loop import LOOPS, TrainResult, train

__all__ = ["LOOPS", "TrainResult", "train"]
