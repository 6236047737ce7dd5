"""Evaluation: the rollout engine, trained policies, seeded evaluations and their statistics."""
