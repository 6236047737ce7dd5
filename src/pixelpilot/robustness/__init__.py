"""Attacks on an agent's sensors and actuators, and the defenses against them (paper 004).

spec.py         parse_attack("pgd:eps=4/255,steps=10") -> AttackSpec; DEFAULT_GRID
schedule.py     always / duty cycle / random bursts (frequency, duration)
perturb.py      pure numpy: DoS fills, noise, occlusion, frozen regions, pixel changes
adversarial.py  torch: FGSM, PGD (untargeted / targeted), transfer from a surrogate
wrappers.py     gymnasium wrappers; make_attacked_env(env, spec, policy)
detector.py     replay/freeze detector and a fallback-action policy guard
play.py         the rollout engine under attack (attacker, detector guard, traces)
metrics.py      failure rule, per-attack summaries, detector rates, the per-sensor table
grid.py         run_attack_grid: clean + each attack on the same episode seeds (lockstep)
report.py       plots and report.md
defenses.py     training defenses: the defense: config section, attack augmentation (an env wrapper)
                and PGD adversarial training (a batch transform), as training hooks
compare.py      vanilla vs defended on the same grid: % of clean kept, the 80 % goal
"""

from pixelpilot.robustness.spec import DEFAULT_GRID, AttackSpec, parse_attack, parse_attacks
from pixelpilot.robustness.vector import make_attacked_vector_env
from pixelpilot.robustness.wrappers import make_attacked_env

__all__ = [
    "DEFAULT_GRID",
    "AttackSpec",
    "make_attacked_env",
    "make_attacked_vector_env",
    "parse_attack",
    "parse_attacks",
]
