"""The driving task's held-out evaluation of a run's checkpoint, the DQN only (issue 43; not part of make bench)

What ``pixelpilot run driving`` reports for the DQN alone (``dqn``) and in the car with its AEB
(``dqn_aeb``), on the task's held-out road pool and episode seeds, without the lane keeper and the
random policy (their figures do not depend on the run) and without the attack study: for a run that
was stopped before its budget, or when the machine has no time for the whole task. Writes OUT (JSON)
and prints the goals' numbers and the crash table.

    .venv/bin/python benchmarks/driving_pick_eval.py --run RUN_DIR --out FILE.json [--checkpoint best] [--episodes 100]

Measured results: docs/experiments/driving.md, "Learning from the shield".
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.tasks.driving import goals
from pixelpilot.tasks.driving.config import DrivingTaskConfig, heldout_config
from pixelpilot.tasks.driving.evaluate import AEB_POLICY, evaluate_policies, policy_names


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True, type=Path)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--checkpoint", default="best", choices=["best", "latest"])
    p.add_argument("--episodes", type=int, default=100)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    task = DrivingTaskConfig(eval_episodes=a.episodes)
    policy = load_policy(a.run, checkpoint=a.checkpoint)
    started = time.perf_counter()
    results, _ = evaluate_policies(policy, heldout_config(policy.config, task), task.eval_episodes, task.eval_seed,
                                   paths=1, frames=1, names=policy_names(aeb=True, baselines=False))
    out = {"run": str(a.run), "checkpoint": a.checkpoint, "checkpoint_step": policy.step,
           "episodes": a.episodes, "seconds": round(time.perf_counter() - started, 1),
           "policies": results, "goals": goals(results, task)}
    atomic_write_json(a.out, out)
    print(f"{a.run} {a.checkpoint} (step {policy.step}), {a.episodes} held-out episodes, {out['seconds']} s")
    for name in ("dqn", AEB_POLICY):
        m = results[name]
        print(f"{name}: route {m['route_completion']:.3f} {m['route_completion_ci95']}, routes finished "
              f"{m['success_rate']:.2f}, collisions {m['collision_rate']:.3f} {m['collision_rate_ci95']}, "
              f"{m['mean_speed_kmh']:.1f} km/h, AEB share {m['aeb_step_share']:.3f}, brake share "
              f"{m['action_distribution'][0]:.2f}")
        for c in m["crashes"]:
            print(f"  crash ep {c['episode']}: {c['with']} at {c['speed_kmh']:.1f} km/h "
                  f"({c['speed_1s_before_kmh']:.1f} 1 s before), braked {c['brake_share_last_1s']:.0%} of the last 1 s")
    for k, g in out["goals"].items():
        print(f"goal {k}: {g['value']:.3f} {g['target']}: {'met' if g['met'] else 'NOT met'}")
    return out


if __name__ == "__main__":
    main()
