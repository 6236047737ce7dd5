"""Training defenses: attack augmentation and PGD adversarial training (issue 5, paper 004).

Both are a ``defense:`` section of the run config (:class:`DefenseConfig`, registered with the config schema below), so a
defended run is an ordinary run whose config.yaml differs from its vanilla twin only there, and
``pixelpilot attack`` compares the two on the same grid.

Attack augmentation (``defense.augment: [SPEC, ...]``). The *training* vector env is wrapped with
each spec in turn (``make_attacked_vector_env``; the evaluation envs, periodic or final, are built
separately and never attacked). Each spec's own schedule decides when it is on, so random bursts
(``frequency``, ``duration``) are the natural form. Replay stores what the agent saw (the attacked
reading, for ``obs`` and ``next_obs`` alike): a deployed agent only ever has the attacked reading,
so that is the state its Q-values must be right for; a clean copy does not exist on a real sensor.
Refused: adversarial kinds (that is ``defense.adversarial``), ``replay`` (it has no schedule and,
once it starts, shows the recording for the rest of the episode), full-time ``dos`` of the whole
state (the agent would never see its sensor) and the action channel (not a reading).

A fail-safe (``defense.fail_safe_action: A``, with a whole-state DoS among the augmentations): where
the DoS blanked a training step's reading the rig executes action A (its rest: the car's brake)
instead of the agent's, stored as a demonstration through the world's shield keys, so the network
learns to stop when it has no data (paper 004's finding (a); robustness/failsafe.py).

PGD adversarial training (``defense.adversarial: {eps, steps, alpha, fraction, start_step}``).
From ``start_step`` env steps on, the first ``fraction`` of every sampled batch (replay batches are
i.i.d., so that is a random share) has its observations replaced by untargeted PGD examples against
the current online Q-network (pushed away from its greedy action; ``robustness.adversarial.perturb``,
random start, the same eps units as the attack specs). The TD target stays computed on the *clean*
next observations: the target says what the clean state is worth, and training
``Q(s + delta, a) -> r + gamma * max Q'(s')`` teaches the network that a perturbation inside the
ball does not change that worth (Madry et al. 2018's min-max with the DQN loss, as in Pattanaik
et al. 2018); perturbing ``s'`` as well would move the targets with the attack instead. Prioritized
replay gets the adversarial rows' TD errors, so the states the attack hurts most are drawn more.
Cost per update: ``steps`` forward+backward passes and one forward on ``fraction * batch_size``
rows on top of the update. Measured on the illumination agent (2 CPU cores, 1 torch thread; the
defaults PGD-3, fraction 0.5): an update costs 2.4x a plain one, and the default 80,000-step
training took 441 s against the vanilla run's 186 s back to back (2.4x); augmentation adds ~0.1 ms
per vector step (~2 s per run). Both defenses are deterministic for a seed (bit-identical reruns).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pixelpilot.core import batch as B
from pixelpilot.config import apply_overrides, config_from_dict, register_section, validate_section
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.numbers import fraction_of_range
from pixelpilot.robustness.adversarial import PGD, perturb
from pixelpilot.robustness.failsafe import FailSafeVectorEnv
from pixelpilot.robustness.spec import ACTION_KINDS, ADVERSARIAL_KINDS, AttackSpec, parse_attack
from pixelpilot.robustness.vector import make_attacked_vector_env
from pixelpilot.training.hooks import TrainHooks

# `augment:NAME,...` shorthands of `pixelpilot defend`: random bursts of each false-data attack.
# dos: ~20 % of readings lost in 5-step bursts (start prob. 0.05 per step); noise: ~50 % of readings
# with 8-grey-level noise (the grid's noise:std=8) in 10-step bursts.
# Plain `augment` is DoS bursts only. Measured on the illumination agent (one seed each, BENCHMARKS.md):
# dos alone keeps 98 % of the vanilla clean return and 89-94 % of its own under duty/random DoS;
# adding the noise bursts cost the clean return (dos+noise 55 % of vanilla, noise alone 87 %) and
# bought nothing, since the vanilla agent already keeps 100 % under noise:std=8.
AUGMENT_PRESETS: dict[str, str] = {
    "dos": "dos:schedule=random,frequency=0.05,duration=5",
    "dos_hold": "dos:fill=hold,schedule=random,frequency=0.05,duration=5",
    "noise": "noise:std=8,schedule=random,frequency=0.1,duration=10",
    "occlude": "occlude:size=8,schedule=random,frequency=0.05,duration=10",
    "freeze": "freeze:size=16,schedule=random,frequency=0.05,duration=10",
    "pixel": "pixel:count=1,schedule=random,frequency=0.1,duration=10",
}
DEFAULT_AUGMENT = ("dos",)
ADVERSARIAL_KEYS = ("eps", "steps", "alpha", "fraction", "start_step")


# --------------------------------------------------------------------------- the config section
class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, validate_assignment=True)


class AdversarialTrainingConfig(_Section):
    """PGD adversarial training (Madry et al. 2018, for DQN as in Pattanaik et al. 2018): a share of
    every batch's observations is replaced by PGD examples against the current online Q-network."""

    # L-inf budget, a fraction of the observation's range as in the attack specs: "4/255" = 4 grey levels
    eps: float | str = "4/255"
    steps: int = Field(3, ge=1, le=100)       # PGD-3: cheap enough for 2 CPU cores (PGD-10 evaluates)
    alpha: float | str | None = None          # step size (fraction of range); null: 2.5*eps/steps (Madry)
    fraction: float = Field(0.5, gt=0.0, le=1.0)  # share of each batch replaced by PGD examples
    start_step: int = Field(0, ge=0)          # env steps before the first adversarial batch

    @field_validator("eps", "alpha", mode="before")
    @classmethod
    def _budget(cls, v, info):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, str))):
            raise ValueError(f"{info.field_name} must be a number such as 4/255 or 0.0157")
        if isinstance(v, int):
            v = float(v)
        if v is not None:
            fraction_of_range(v, info.field_name)
        return v

    @property
    def eps_value(self) -> float:
        return fraction_of_range(self.eps, "eps")

    @property
    def alpha_value(self) -> float | None:
        return None if self.alpha is None else fraction_of_range(self.alpha, "alpha")


class DefenseConfig(_Section):
    """Training defenses (paper 004). Only the training envs are attacked; evaluation envs never are."""

    # attack specs put on the training envs (observation attacks with a schedule, e.g.
    # "dos:schedule=random,frequency=0.05,duration=5", "noise:std=8,frequency=0.1,duration=10");
    # each spec's own schedule decides when it is on, the specs are applied one after the other
    augment: list[str] = Field(default_factory=list)
    adversarial: AdversarialTrainingConfig | None = None
    # the action a training step executes (and stores as a demonstration) where a whole-state DoS of
    # ``augment`` blanked the reading: the rig's rest, e.g. the car's brake (0). null: the agent's own.
    # Needs a world with a shield and ``shield: {store: executed}`` (robustness/failsafe.py)
    fail_safe_action: int | None = Field(None, ge=0)

    @field_validator("augment")
    @classmethod
    def _specs(cls, v: list[str]) -> list[str]:
        for text in v:
            try:
                check_augment_spec(text)
            except PixelpilotError as exc:
                raise ValueError(str(exc)) from None
        if len(set(v)) != len(v):
            raise ValueError("an attack is listed twice; list each once")
        return v

    @model_validator(mode="after")
    def _fail_safe(self) -> "DefenseConfig":
        if self.fail_safe_action is not None and not any(
                (spec := parse_attack(t)).kind == "dos" and spec.sensor is None for t in self.augment):
            raise ValueError("fail_safe_action needs an augmentation that blanks the whole state: add a DoS "
                             "without sensor= to augment (e.g. defend --defense augment:dos)")
        return self


register_section("defense", DefenseConfig)


# --------------------------------------------------------------------------- attack augmentation
def check_augment_spec(text: str) -> AttackSpec:
    """Parse one augmentation spec and refuse the kinds training cannot use (one-line errors)."""
    spec = parse_attack(text)
    if spec.kind in ADVERSARIAL_KINDS:
        raise PixelpilotError(
            f"defense.augment {text!r}: {spec.kind} is adversarial; use defense.adversarial "
            "(PGD examples in the update) instead"
        )
    if spec.kind in ACTION_KINDS:
        raise PixelpilotError(
            f"defense.augment {text!r}: augmentation attacks readings, not actions; "
            f"use one of dos, noise, occlude, freeze, pixel"
        )
    if spec.kind == "replay":
        raise PixelpilotError(
            f"defense.augment {text!r}: replay has no schedule and replays to the episode's end; "
            "use dos/noise/occlude/freeze/pixel with schedule=random"
        )
    if spec.kind == "dos" and spec["schedule"] == "always" and spec.sensor is None:
        raise PixelpilotError(
            f"defense.augment {text!r}: a full-time DoS of the whole state leaves nothing to learn "
            "from; add schedule=random,frequency=0.05,duration=5 (or duty=..., or sensor=KEY)"
        )
    return spec


def augment_training_env(envs: gym.vector.VectorEnv, specs: list[str]) -> gym.vector.VectorEnv:
    """The training vector env under every augmentation spec, one wrapper per spec (each checks the
    observation space and keeps readings inside it; randomness seeded from the reset seed)."""
    for text in specs:
        envs = make_attacked_vector_env(envs, check_augment_spec(text))
    return envs


# --------------------------------------------------------------------------- adversarial training
def adversarial_batch(
    net: Any,
    obs: Any,
    space: gym.Space,
    eps: float,
    steps: int,
    fraction: float,
    rng: np.random.Generator,
    alpha: float | None = None,
) -> tuple[Any, int]:
    """``obs`` with its first ``round(fraction * B)`` rows replaced by untargeted PGD examples
    against ``net`` (random start); returns the new batch (the input is not modified) and the
    number of perturbed rows. Rows stay in the eps-ball and in the space (uint8 stays uint8)."""
    b = B.batch_size(obs)
    k = min(b, math.floor(fraction * b + 0.5))
    if k == 0:
        return obs, 0
    adv = perturb(net, B.take(obs, slice(0, k)), space, PGD(eps, steps=steps, alpha=alpha, random_start=True), rng=rng)
    return B.concat([adv, B.take(obs, slice(k, None))]), k


class AdversarialBatches:
    """The ``batch_transform`` hook of PGD adversarial training: the first ``fraction`` of each
    sampled batch becomes PGD examples against the online Q-network (seeded per run)."""

    def __init__(self, cfg: AdversarialTrainingConfig, seed: int = 0):
        self.cfg = cfg
        self.rng = np.random.default_rng([seed, 0xAD7])

    def __call__(self, net: Any, obs: Any, space: gym.Space) -> Any:
        c = self.cfg
        return adversarial_batch(net, obs, space, c.eps_value, c.steps, c.fraction, self.rng, c.alpha_value)[0]


def defense_hooks(cfg, hooks: TrainHooks | None = None) -> TrainHooks:
    """The training hooks of a run config's ``defense:`` section (``hooks`` kept for the rest)."""
    hooks = replace(hooks) if hooks is not None else TrainHooks()
    d = cfg.defense
    if d is None:
        return hooks
    hooks.sections = hooks.sections | {"defense"}
    if d.fail_safe_action is not None and (cfg.shield is None or cfg.shield.store != "executed"):
        raise PixelpilotError("defense.fail_safe_action: the override must be stored as the action the rig "
                              "executed; add the world's shield section (shield: {store: executed, margin: true})")
    if d.augment:   # the fail-safe needs an augmentation (DefenseConfig checks it), so it wraps only here
        specs, action = list(d.augment), d.fail_safe_action
        hooks.wrap_env = lambda envs: (augment_training_env(envs, specs) if action is None else
                                       FailSafeVectorEnv(augment_training_env(envs, specs), action))
    if d.adversarial is not None:
        # a DQN samples no batch before learning_starts
        first = max(d.adversarial.start_step, cfg.agent.learning_starts if cfg.agent.algo == "dqn" else 0)
        if first >= cfg.train.total_timesteps:
            raise PixelpilotError(f"defense.adversarial.start_step={d.adversarial.start_step}: the first adversarial "
                                  f"batch would come at env step {first:,}, but the run trains "
                                  f"{cfg.train.total_timesteps:,} (train.total_timesteps): the defense would never "
                                  "start; lower start_step (or agent.learning_starts) or train longer")
        hooks.batch_transform = AdversarialBatches(d.adversarial, cfg.train.seed)
        hooks.batch_transform_start = d.adversarial.start_step
    return hooks


# --------------------------------------------------------------------------- `pixelpilot defend`
def _fail(text: str, problem: str, fix: str) -> PixelpilotError:
    return PixelpilotError(f"defense {text!r}: {problem}; {fix}")


def parse_defense_specs(specs: list[str]) -> dict:
    """``--defense`` specs of ``pixelpilot defend`` -> a ``defense:`` config section (a dict).

    - ``augment``: the ``dos`` preset; ``augment:dos,noise,occlude``: named presets
      (see AUGMENT_PRESETS); full specs go in the config (``--set defense.augment=[...]``).
    - ``adversarial``: PGD-3 at 4/255 on half of each batch; ``adversarial:eps=4/255,steps=3,
      fraction=0.5,alpha=1/255,start_step=0``.

    Several specs combine (``--defense augment --defense adversarial``); each kind once.
    """
    if not specs:
        raise PixelpilotError("defend needs --defense SPEC: augment[:dos,noise,...] or adversarial[:eps=4/255,...]")
    out: dict[str, Any] = {}
    for text in specs:
        kind, _, rest = str(text).replace(" ", "").partition(":")
        items = [x for x in rest.split(",") if x]
        if kind in out:
            raise _fail(text, f"{kind} is given twice", "give each defense once")
        if kind == "augment":
            names = items or list(DEFAULT_AUGMENT)
            for n in names:
                if n not in AUGMENT_PRESETS:
                    raise _fail(text, f"unknown augmentation {n!r}", f"use: {', '.join(AUGMENT_PRESETS)}")
            if len(set(names)) != len(names):
                raise _fail(text, "an augmentation is named twice", "name each once")
            out["augment"] = [AUGMENT_PRESETS[n] for n in names]
        elif kind == "adversarial":
            section: dict[str, Any] = {}
            for item in items:
                key, eq, raw = item.partition("=")
                if not eq or key not in ADVERSARIAL_KEYS:
                    raise _fail(text, f"{item!r} is not one of {', '.join(k + '=' for k in ADVERSARIAL_KEYS)}",
                                "write e.g. adversarial:eps=4/255,steps=3")
                if key in section:
                    raise _fail(text, f"{key!r} is given twice", "give each parameter once")
                if key in ("eps", "alpha"):
                    section[key] = raw
                else:
                    try:
                        section[key] = float(raw) if key == "fraction" else int(raw)
                    except ValueError:
                        raise _fail(text, f"{key}={raw} is not a number", f"fix the value of {key}") from None
            try:
                validate_section(AdversarialTrainingConfig, section, "adversarial", source=f"defense {text!r}")
            except PixelpilotError as exc:
                raise PixelpilotError(str(exc).split("; fix it")[0] + "; fix the value in --defense") from None
            out["adversarial"] = section
        else:
            raise _fail(text, f"unknown defense {kind!r}",
                        "use augment[:dos,noise,...] or adversarial[:eps=4/255,steps=3,fraction=0.5]")
    return out


def defended_config(cfg, specs: list[str], overrides: list[str] | None = None):
    """The vanilla run's config plus the defense (same env, agent, budget and seed: comparable; a
    run trained on a torch batch retrains on the numpy batch of its world). ``overrides`` may only
    touch ``defense.*``."""
    if cfg.defense is not None and (cfg.defense.augment or cfg.defense.adversarial is not None):
        raise PixelpilotError("--run already trained with a defense; pass the vanilla run it came from")
    for item in overrides or []:
        if not item.strip().startswith("defense."):
            raise PixelpilotError(
                f"--set {item}: defend keeps the run's config so the two runs compare; only defense.* "
                "may be set (train a new vanilla run to change anything else)"
            )
    data = cfg.model_dump(mode="json")
    if data["env"].get("vectorization") == "torch":
        # the defense's hooks read numpy batches: the same world's numpy batch (same frames and layouts)
        data["env"]["vectorization"] = "native"
    data["defense"] = parse_defense_specs(specs)
    apply_overrides(data, list(overrides or []))
    return config_from_dict(data, source="defense")


__all__ = [
    "AUGMENT_PRESETS",
    "DEFAULT_AUGMENT",
    "adversarial_batch",
    "augment_training_env",
    "check_augment_spec",
    "AdversarialBatches",
    "AdversarialTrainingConfig",
    "DefenseConfig",
    "defense_hooks",
    "defended_config",
    "parse_defense_specs",
]
