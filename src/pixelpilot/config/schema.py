"""Typed, validated run configuration.

A run is described by one YAML file with the sections below. Every section rejects unknown keys,
wrong types and out-of-range values with one line naming the key. ``--set a.b=value`` overrides a
value (the value is parsed as YAML, so ``--set agent.double=false`` gives a bool). Names follow
Stable-Baselines3 where one exists, so users recognise them.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from pixelpilot.errors import ConfigError


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, validate_assignment=True)


class EnvConfig(_Section):
    id: str = "CartPole-v1"
    kwargs: dict[str, Any] = Field(default_factory=dict)
    # Evaluation env arguments, merged over ``kwargs`` (e.g. held-out layouts or test images).
    eval_kwargs: dict[str, Any] = Field(default_factory=dict)
    num_envs: int = Field(1, ge=1, le=4096)
    # sync/async: gymnasium's SyncVectorEnv/AsyncVectorEnv; native: the env's own batched version.
    vectorization: Literal["sync", "async", "native"] = "sync"


class NetworkConfig(_Section):
    # nature | illumination | navigation | two_branch | mlp (see pixelpilot.agents.networks)
    name: str = "mlp"
    hidden_sizes: list[int] = Field(default_factory=lambda: [256, 256])  # mlp layers
    filters: list[int] | None = None        # conv filters per layer (network default if null)
    # Zero-padding per conv layer (network default if null). nature: [0, 0, 0] as in Mnih et al. 2015;
    # paper 002 Table 1's sizes (200 -> 49 -> 24 -> 22) need [0, 1, 0].
    conv_padding: list[int] | None = None
    fc_size: int | None = Field(None, ge=1)  # width of the FC layer (network default if null)
    dropout: float = Field(0.25, ge=0.0, lt=1.0)  # navigation network's Dropout layers
    dueling_hidden: int | None = Field(None, ge=1)  # hidden width of the dueling streams


class AgentConfig(_Section):
    double: bool = True
    dueling: bool = False
    prioritized: bool = False
    n_step: int = Field(1, ge=1, le=100)
    gamma: float = Field(0.99, ge=0.0, le=1.0)
    # The learner's targets use reward * reward_scale (replay and logs keep the env's reward): large
    # rewards such as a -300 crash would otherwise take thousands of Huber-clipped steps to learn.
    reward_scale: float = Field(1.0, gt=0.0)
    learning_rate: float = Field(1e-4, gt=0.0, le=1.0)
    adam_eps: float = Field(1e-8, gt=0.0)
    batch_size: int = Field(32, ge=1)
    learning_starts: int = Field(1000, ge=0)
    train_freq: int = Field(4, ge=1)          # env steps (per env) between training rounds
    gradient_steps: int = Field(1, ge=1)      # gradient steps per training round
    # Target network update: every ``target_update_interval`` env steps, hard (tau=1) or Polyak.
    target_update_interval: int = Field(1000, ge=1)
    tau: float = Field(1.0, gt=0.0, le=1.0)
    loss: Literal["huber", "mse"] = "huber"
    huber_delta: float = Field(1.0, gt=0.0)
    max_grad_norm: float | None = Field(10.0, gt=0.0)
    exploration_initial_eps: float = Field(1.0, ge=0.0, le=1.0)
    exploration_final_eps: float = Field(0.05, ge=0.0, le=1.0)
    exploration_fraction: float = Field(0.1, ge=0.0, le=1.0)
    eval_epsilon: float = Field(0.0, ge=0.0, le=1.0)


class ReplayConfig(_Section):
    capacity: int = Field(100_000, ge=1)
    alpha: float = Field(0.6, ge=0.0)          # prioritized: priority exponent
    beta0: float = Field(0.4, ge=0.0, le=1.0)  # prioritized: importance exponent, annealed to 1
    priority_eps: float = Field(1e-6, gt=0.0)
    frame_stack: int = Field(1, ge=1)         # observations are stacks of this many frames (axis 0)
    max_memory_fraction: float = Field(0.8, gt=0.0, le=1.0)  # of available memory


class TrainConfig(_Section):
    total_timesteps: int = Field(50_000, ge=1)
    seed: int = Field(0, ge=0)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    # CPU threads for torch; 0 = auto: half the cores (at least 1). Small DQN nets gain little from
    # more threads, and oversubscribing cores shared with envs/renderers can slow training 10-30x.
    torch_threads: int = Field(0, ge=0)
    log_interval: int = Field(1000, ge=1)      # env steps between progress.jsonl rows
    checkpoint_interval: int = Field(10_000, ge=1)
    keep_checkpoints: int = Field(2, ge=1)
    # Save the replay buffer with each checkpoint so that resume continues with the same data:
    # auto = only when it is smaller than save_replay_max_mib.
    save_replay: Literal["auto", "always", "never"] = "auto"
    save_replay_max_mib: int = Field(512, ge=0)


class EvalConfig(_Section):
    episodes: int = Field(10, ge=1)
    seed: int = Field(1_000_000, ge=0)  # far from training seeds: evaluation episodes are unseen
    num_envs: int = Field(1, ge=1)
    # Evaluate every ``interval`` env steps during training (0 = off): evaluations.jsonl, TensorBoard
    # eval/mean_return, and checkpoints/best/ holds the weights with the best mean return so far.
    interval: int = Field(0, ge=0)


def _fraction_of_range(value: float | str, name: str) -> float:
    """``4/255`` or ``0.0157``: a budget as a fraction of the observation's range, as attack specs write it."""
    from pixelpilot.attacks.spec import _number

    v = _number(value) if isinstance(value, str) else float(value)
    if not 0.0 < v <= 1.0:
        raise ValueError(f"{name}={value} is not in (0, 1]; it is a fraction of the observation's range "
                         "(4 grey levels of a uint8 image: 4/255)")
    return v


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
            _fraction_of_range(v, info.field_name)
        return v

    @property
    def eps_value(self) -> float:
        return _fraction_of_range(self.eps, "eps")

    @property
    def alpha_value(self) -> float | None:
        return None if self.alpha is None else _fraction_of_range(self.alpha, "alpha")


class DefenseConfig(_Section):
    """Training defenses (paper 004 issue 5; see pixelpilot.attacks.defenses). Only the training
    envs are attacked; evaluation envs never are."""

    # attack specs put on the training envs (observation attacks with a schedule, e.g.
    # "dos:schedule=random,frequency=0.05,duration=5", "noise:std=8,frequency=0.1,duration=10");
    # each spec's own schedule decides when it is on, the specs are applied one after the other
    augment: list[str] = Field(default_factory=list)
    adversarial: AdversarialTrainingConfig | None = None

    @field_validator("augment")
    @classmethod
    def _specs(cls, v: list[str]) -> list[str]:
        from pixelpilot.attacks.defenses import check_augment_spec
        from pixelpilot.errors import PixelpilotError

        for text in v:
            try:
                check_augment_spec(text)
            except PixelpilotError as exc:
                raise ValueError(str(exc)) from None
        if len(set(v)) != len(v):
            raise ValueError("an attack is listed twice; list each once")
        return v


class RunConfig(_Section):
    name: str = "run"
    env: EnvConfig = Field(default_factory=EnvConfig)
    network: NetworkConfig = Field(default_factory=NetworkConfig)
    agent: AgentConfig = Field(default_factory=AgentConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    # Task-specific settings, validated by the task itself (see validate_section).
    task: dict[str, Any] = Field(default_factory=dict)
    # Training defenses (null: none). Left out of the saved config when null, so that runs without a
    # defense keep byte-identical config.yaml files.
    defense: DefenseConfig | None = None

    @model_serializer(mode="wrap")
    def _omit_no_defense(self, handler):
        data = handler(self)
        if isinstance(data, dict) and data.get("defense", 0) is None:
            del data["defense"]
        return data

    @model_validator(mode="after")
    def _check(self) -> RunConfig:
        if self.agent.exploration_final_eps > self.agent.exploration_initial_eps:
            raise ValueError("agent.exploration_final_eps must be <= agent.exploration_initial_eps")
        return self


# --------------------------------------------------------------------------------------------
# YAML loading. PyYAML follows YAML 1.1, where "1e-3" is a string; accept it as a float, as users
# expect.


class _Loader(yaml.SafeLoader):
    pass


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def parse_yaml(text: str, source: str = "<string>") -> Any:
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{source}:{where} malformed YAML ({problem}); fix the file's syntax") from None


def _format_error(exc: ValidationError, prefix: str, source: str) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
    if err["type"] == "extra_forbidden":
        return f"{source}: unknown key '{loc}'; remove it or check its spelling"
    value = err.get("input")
    shown = "" if isinstance(value, dict) else f" (got {value!r})"
    msg = err["msg"].removeprefix("Value error, ")
    where = f"'{loc}'" if loc else "config"
    return f"{source}: {where}: {msg}{shown}; fix it in the file or with --set {loc or 'KEY'}=VALUE"


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``a.b=value`` overrides (value parsed as YAML) to a nested dict, in place."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not KEY=VALUE; write it as --set agent.gamma=0.99")
        key, raw = item.split("=", 1)
        parts = [p for p in key.strip().split(".") if p]
        if not parts:
            raise ConfigError(f"override {item!r} has an empty key; write it as --set agent.gamma=0.99")
        node = data
        for p in parts[:-1]:
            child = node.get(p)
            if child is None:
                child = node[p] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"override {item!r}: '{p}' is not a section")
            node = child
        node[parts[-1]] = parse_yaml(raw, source=f"--set {key}")
    return data


def config_from_dict(data: Any, source: str = "config") -> RunConfig:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a mapping of sections (env, agent, ...)")
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_error(exc, "", source)) from None


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                base: dict | None = None) -> RunConfig:
    """Load a YAML config (or start from ``base``), apply overrides, validate."""
    data: Any = dict(base or {})
    source = "config"
    if path is not None:
        path = Path(path)
        source = str(path)
        if not path.is_file():
            raise ConfigError(f"config file {path} not found; pass an existing YAML file")
        data = parse_yaml(path.read_text(), source=source)
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: top level must be a mapping of sections (env, agent, ...)")
    data = apply_overrides(data, list(overrides or []))
    return config_from_dict(data, source=source)


def config_to_yaml(cfg: RunConfig) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


def validate_section(model: type[BaseModel], data: Any, prefix: str, source: str = "config") -> Any:
    """Validate a task's own section (``task:``) with its pydantic model, one-line errors."""
    try:
        return model.model_validate(data or {})
    except ValidationError as exc:
        raise ConfigError(_format_error(exc, prefix, source)) from None
