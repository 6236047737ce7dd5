"""Typed, validated run configuration: the core sections and a registry for the others.

A run is described by one YAML file with the sections below. Every section rejects unknown keys,
wrong types and out-of-range values with one line naming the key. Names follow Stable-Baselines3
where one exists, so users recognise them. Layers above the core (training defenses, for one)
register their own top-level section with :func:`register_section`; ``config`` imports none of them.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

PositiveInt = Annotated[int, Field(ge=1)]
NonNegativeInt = Annotated[int, Field(ge=0)]
MAX_SEED = 2**32 - 1  # numpy's legacy seeding and gymnasium's reset take 32-bit seeds
# a trillion env steps: years of simulation at 10k steps/s, so a larger total is a typo (or an overflow)
MAX_TIMESTEPS = 10**12
# a run's name is a folder in runs/: one path component, no separator, no leading dot
RUN_NAME = r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$"


def first_non_finite(value: Any, where: str) -> str | None:
    """The key path of the first NaN or infinite number inside nested dicts/lists, else None."""
    if isinstance(value, float) and not math.isfinite(value):
        return where
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = first_non_finite(v, f"{where}.{k}")
        if found is not None:
            return found
    return None


class _Section(BaseModel):
    # allow_inf_nan=False: a NaN or .inf anywhere (reward_scale: .inf) is refused like any bad value
    model_config = ConfigDict(extra="forbid", strict=True, validate_assignment=True, allow_inf_nan=False)


class WrapperConfig(_Section):
    """One gymnasium wrapper of ``env.wrappers``: ``name`` is its ``module:Class`` path (imported when
    the env is made), ``kwargs`` its keyword arguments after the env."""

    name: str = Field(min_length=3)
    kwargs: dict[str, Any] = Field(default_factory=dict)
    # Training envs only (reward clipping, a life lost ending an "episode"): evaluations, attacks and the
    # exported model's env play whole games with the game's own rewards.
    train_only: bool = False

    @field_validator("name")
    @classmethod
    def _module_class(cls, v: str) -> str:
        module, _, attr = v.partition(":")
        if not module or not attr.isidentifier():
            raise ValueError(f"{v!r} is not a 'module:Class' path; write e.g. gymnasium.wrappers:AtariPreprocessing")
        return v


class EnvConfig(_Section):
    id: str = "CartPole-v1"
    kwargs: dict[str, Any] = Field(default_factory=dict)
    # Evaluation env arguments, merged over ``kwargs`` (e.g. held-out layouts or test images).
    eval_kwargs: dict[str, Any] = Field(default_factory=dict)
    # Gymnasium wrappers applied in order to every env the run makes (training, evaluation, attacks,
    # export), e.g. [{name: "gymnasium.wrappers:AtariPreprocessing", kwargs: {frame_skip: 1}}]. Frames are
    # stacked by replay.frame_stack, after the list (so a stacking wrapper here is refused). Left out of a
    # saved config when empty, so older runs' configs and digests are unchanged.
    wrappers: list[WrapperConfig] = Field(default_factory=list)
    num_envs: int = Field(1, ge=1, le=4096)
    # sync/async: gymnasium's SyncVectorEnv/AsyncVectorEnv; native: the env's own batched version;
    # ray: the envs split over Ray actors (pixelpilot.envs.ray_vector), same frames as sync; torch: the
    # world's batch of tensors on train.device (navigation), stepped by PQN's device rollout; envpool:
    # EnvPool's C++ batch of the same game for the training envs (pixelpilot.envs.envpool_vector), its
    # preprocessing from envpool_kwargs; evaluations play the gymnasium env through env.wrappers.
    vectorization: Literal["sync", "async", "native", "ray", "torch", "envpool"] = "sync"
    # vectorization=envpool only (left out of a saved config when unset): envpool.make's keyword
    # arguments (episodic_life, reward_clip, noop_max, repeat_action_probability, ...).
    envpool_kwargs: dict[str, Any] | None = None
    # replay.frame_stack, copied here by RunConfig: every env of the run stacks that many frames
    _frame_stack: int = PrivateAttr(1)
    # vectorization=ray only; left out of a saved config when unset, so older runs' configs (and their
    # checkpoints' digests) are unchanged. ray_actors: processes (None: one per CPU Ray has, at most
    # num_envs); ray_batch: what each actor steps its envs with (None: sync; native: the world's batch).
    ray_actors: int | None = Field(None, ge=1, le=4096)
    ray_batch: Literal["sync", "native"] | None = None

    @model_validator(mode="after")
    def _check_ray(self) -> "EnvConfig":
        if self.vectorization != "ray" and (self.ray_actors is not None or self.ray_batch is not None):
            raise ValueError("env.ray_actors and env.ray_batch are read with env.vectorization: ray only; "
                             "set env.vectorization=ray or remove them")
        if self.ray_actors is not None and self.ray_actors > self.num_envs:
            raise ValueError(f"env.ray_actors={self.ray_actors} is more than env.num_envs={self.num_envs}: each "
                             "actor holds at least one env; lower env.ray_actors or raise env.num_envs")
        if self.envpool_kwargs is not None and self.vectorization != "envpool":
            raise ValueError("env.envpool_kwargs is read with env.vectorization: envpool only; set "
                             "env.vectorization=envpool or remove it")
        return self

    @property
    def frame_stack(self) -> int:
        """Frames each observation stacks (replay.frame_stack of the run this env belongs to)."""
        return self._frame_stack

    @model_serializer(mode="wrap")
    def _omit_unset_ray(self, handler):
        data = handler(self)
        if isinstance(data, dict):
            for key in ("ray_actors", "ray_batch", "envpool_kwargs"):
                if key in data and data[key] is None:
                    del data[key]
            if data.get("wrappers") == []:
                del data["wrappers"]
        return data


class EncoderConfig(_Section):
    """One encoder (a tower per sensor key): a registered name, ``conv`` with ``layers``, or a
    plug-in ``"package.module:factory"`` (see pixelpilot.models.encoders)."""

    # nature | strided | conv_pool | two_branch | conv | mlp, or "module:factory" (the paper names
    # illumination = strided and navigation = conv_pool are aliases)
    name: str = "mlp"
    hidden_sizes: list[PositiveInt] = Field(default_factory=lambda: [256, 256], min_length=1)  # mlp layers
    filters: list[PositiveInt] | None = Field(None, min_length=1)  # conv filters per layer (network default if null)
    # Zero-padding per conv layer (network default if null). nature: [0, 0, 0] as in Mnih et al. 2015;
    # paper 002 Table 1's sizes (200 -> 49 -> 24 -> 22) need [0, 1, 0].
    conv_padding: list[NonNegativeInt] | None = Field(None, min_length=1)
    # conv: one entry per layer, [filters, kernel, stride] with optional padding and max-pool size,
    # e.g. the MinAtar net: [[16, 3, 1]] with fc_size 128
    layers: list[list[int]] | None = None
    dropout: float = Field(0.25, ge=0.0, lt=1.0)  # conv_pool network's Dropout layers
    layer_norm: bool = False  # LayerNorm after each hidden layer (conv: per channel map; FC; mlp)
    # Image batches laid out NHWC (torch.channels_last) before the first conv: oneDNN's NHWC conv kernels,
    # faster on CPUs for the Atari-sized nets (docs/experiments/atari.md), but summing in another order, so
    # results differ from NCHW's in the last bits; off keeps every other config's numbers as they were
    channels_last: bool = False

    @field_validator("layers")
    @classmethod
    def _layers(cls, v: list[list[int]] | None) -> list[list[int]] | None:
        for i, layer in enumerate(v or []):
            if not 3 <= len(layer) <= 5:
                raise ValueError(f"layer {i} is {layer}; write [filters, kernel, stride] with optional "
                                 "padding and pool, e.g. [16, 3, 1]")
            f, k, s, *rest = layer
            if f < 1 or k < 1 or s < 1 or any(x < 0 for x in rest) or (len(rest) == 2 and rest[1] < 1):
                raise ValueError(f"layer {i} is {layer}; filters, kernel, stride and pool must be >= 1 "
                                 "and padding >= 0")
        if v is not None and not v:
            raise ValueError("conv needs at least one layer, e.g. [[16, 3, 1]]")
        return v


class NetworkConfig(EncoderConfig):
    fc_size: int | None = Field(None, ge=1)  # width of the FC layer (network default if null)
    dueling_hidden: int | None = Field(None, ge=1)  # hidden width of the dueling streams
    # Per-sensor encoders of a dict observation: key -> a name or an encoder section; keys not named
    # use the network's own encoder. e.g. {camera: nature, lidar: {name: conv, layers: [[32, 5, 2]]}}
    encoders: dict[str, str | EncoderConfig] = Field(default_factory=dict)

    def encoder_for(self, key: str) -> EncoderConfig:
        spec = self.encoders.get(key)
        if spec is None:
            return self
        if isinstance(spec, str):
            return EncoderConfig(name=spec, dropout=self.dropout, layer_norm=self.layer_norm,
                                 channels_last=self.channels_last)
        return spec


class AgentConfig(_Section):
    # dqn: replay + target network (agents/dqn.py); pqn: parallel envs, Q(lambda) on short rollouts,
    # no replay and no target network (agents/pqn.py, Gallici et al. 2024)
    algo: Literal["dqn", "pqn"] = "dqn"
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
    # DQfD's large-margin loss (Hester et al. 2018, J_E) on the transitions whose action came from the
    # guide: lambda * mean over the batch of [max_a (Q(s,a) + margin * [a != a_guide]) - Q(s,a_guide)],
    # so the guide's action stays margin above the others. 0 = off; DQfD: lambda 1.0, margin 0.8.
    # Needs a guide: section.
    demo_loss_weight: float = Field(0.0, ge=0.0)
    demo_margin: float = Field(0.8, ge=0.0)
    # Train on each sampled transition turned or mirrored by one of the picture's eight symmetries,
    # drawn per sample, its action turned with it (training/augment.py). Only for worlds that declare
    # their actions' moves (the navigation world does); DQN's replay samples, PQN's minibatches.
    symmetry_augment: bool = False
    # Act (in training and in every evaluation) on the Q-values averaged over the eight turned and
    # mirrored pictures, each action turned with its picture (models/symmetric.py): an exactly
    # equivariant greedy policy whose copies' errors partly cancel; 8 forward passes per action.
    # Same worlds as symmetry_augment; updates and targets use the plain network.
    symmetry_average: bool = False
    max_grad_norm: float | None = Field(10.0, gt=0.0)
    exploration_initial_eps: float = Field(1.0, ge=0.0, le=1.0)
    exploration_final_eps: float = Field(0.05, ge=0.0, le=1.0)
    exploration_fraction: float = Field(0.1, ge=0.0, le=1.0)
    eval_epsilon: float = Field(0.0, ge=0.0, le=1.0)
    # PQN only: rollouts of num_steps vector steps, then update_epochs passes over num_minibatches
    # shuffled minibatches of the num_envs * num_steps transitions; Q(lambda) with q_lambda
    num_steps: int = Field(32, ge=1)
    num_minibatches: int = Field(4, ge=1)
    update_epochs: int = Field(4, ge=1)
    q_lambda: float = Field(0.65, ge=0.0, le=1.0)
    anneal_lr: bool = False  # linearly to 0 over total_timesteps (CleanRL's pqn.py does)
    # PQN only, not in the PQN paper: keep the last terminal_memory transitions that ended an episode
    # (their target is the reward alone, whatever the policy: no staleness) and add terminal_samples of
    # them to every minibatch, so a rare crash is not forgotten once its rollout is dropped. 0: off
    terminal_memory: int = Field(0, ge=0)
    terminal_samples: int = Field(0, ge=0)
    # PQN only: the precision of the Q-network's forward passes in training (acting, bootstrap values,
    # updates; weights, gradients, Adam and the loss stay float32): bfloat16 is torch.autocast's mixed
    # precision, ~1.8x faster updates of the Nature CNN on a CPU with native bf16 (avx512_bf16 / AMX) or a
    # GPU, slower where it is emulated; auto = bfloat16 where the device does it natively, else float32
    # (agents/pqn.py). Evaluation, export and serve run float32 whatever this says
    precision: Literal["float32", "bfloat16", "auto"] = "float32"


class ReplayConfig(_Section):
    capacity: int = Field(100_000, ge=1)
    alpha: float = Field(0.6, ge=0.0)          # prioritized: priority exponent
    beta0: float = Field(0.4, ge=0.0, le=1.0)  # prioritized: importance exponent, annealed to 1
    priority_eps: float = Field(1e-6, gt=0.0)
    frame_stack: int = Field(1, ge=1)         # observations are stacks of this many frames (axis 0)
    max_memory_fraction: float = Field(0.8, gt=0.0, le=1.0)  # of available memory


class TrainConfig(_Section):
    total_timesteps: int = Field(50_000, ge=1, le=MAX_TIMESTEPS)
    seed: int = Field(0, ge=0, le=MAX_SEED)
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
    seed: int = Field(1_000_000, ge=0, le=MAX_SEED)  # far from training seeds: evaluation episodes are unseen
    num_envs: int = Field(1, ge=1)
    # Evaluate every ``interval`` env steps during training (0 = off): evaluations.jsonl, TensorBoard
    # eval/mean_return, and checkpoints/best/ holds the weights with the best ``best_metric`` so far.
    interval: int = Field(0, ge=0)
    # what "best" means: mean_return, or a metric the world declares (its name in metrics.json, e.g.
    # mean_distance_error for ActiveShooting-v0); lower is better where the world says so
    best_metric: str = Field("mean_return", min_length=1)
    # episodes a task's report shows as videos (H.264 MP4 + GIF, pixelpilot.evaluation.record): a few,
    # so a report stays quick to make and to read; 0 = none
    video_episodes: int = Field(2, ge=0, le=20)
    # each periodic evaluation also logs its first episode to TensorBoard (eval/episode: the GIF the
    # video writer makes, its first 120 steps at half size, in the Images tab); off: it costs that
    # episode's drawing and encoding at every evaluation. Not part of the run's identity (resume ignores it)
    tensorboard_video: bool = False
    # pixelpilot run: play checkpoints/best and the last checkpoint again on this many fresh episodes
    # (pixelpilot.tasks.pick) and evaluate the best only where it is ahead there; 0 = the best as the
    # periodic evaluation found it. Not part of the run's identity (a finished run is re-picked)
    confirm_episodes: int = Field(0, ge=0, le=10_000)


# Top-level sections that layers above ``config`` add (name -> pydantic model), e.g. ``defense``.
SECTIONS: dict[str, type[BaseModel]] = {}


def register_section(name: str, model: type[BaseModel]) -> None:
    """Let ``name:`` appear in run configs, validated by ``model`` (left out of config.yaml if null)."""
    SECTIONS[name] = model


def _nested_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    if err["type"] == "extra_forbidden":
        return f"unknown key '{loc}'; remove it or check its spelling"
    msg = err["msg"].removeprefix("Value error, ")
    return f"{loc}: {msg}" if loc else msg


class GuideConfig(_Section):
    """Exploration guided by a world's scripted policy, as demonstrations in the replay (DQfD's idea,
    Hester et al. 2018; its margin loss is agent.demo_loss_weight): each env step takes the guide's action with
    probability ``fraction``, annealed linearly from ``initial_fraction`` to ``final_fraction`` over
    ``fraction_steps`` env steps, and the agent's epsilon-greedy action otherwise (random ones before
    learning_starts). The DQN learns off-policy from both; PQN's rollout takes them as it takes its
    epsilon-greedy steps (Peng's Q(lambda) does not correct for either). Not in any of the papers: a
    run with a guide says so in its config, and the learner that is evaluated acts alone."""

    policy: str = "scripted"      # a name in the env's metadata["pixelpilot.guides"]
    initial_fraction: float = Field(0.5, ge=0.0, le=1.0)
    final_fraction: float = Field(0.0, ge=0.0, le=1.0)
    fraction_steps: int = Field(100_000, ge=1)


class ShieldConfig(_Section):
    """Learning from a world's shield (Driving-v0's AEB; ``metadata["pixelpilot.shield"]``): the shield
    overrides unsafe actions in training and its interventions become part of what the DQN learns
    (safe RL by shielding, Alshiekh et al. 2018; learning from interventions, Saunders et al. 2018). The
    cost of an override (the world's, e.g. Driving-v0's ``aeb_penalty``) is added to the stored reward
    whatever this section says; this section says which action an overridden step is stored with and
    whether it is a demonstration for the margin loss. Needs the shield switched on in ``env.kwargs``."""

    # executed: the shield's action (the brake), true to the dynamics that produced the next state, so
    # the learner models the car without the shield (DQfD / learning from interventions). agent: the
    # agent's own action with the cost (Saunders et al.'s blocker), a model of the shielded car
    store: Literal["agent", "executed"] = "executed"
    # overridden steps count as demonstrations of the executed action for agent.demo_loss_weight's DQfD
    # margin loss (it pushes Q(brake) agent.demo_margin above the agent's other actions there)
    margin: bool = True


class RunConfig(_Section):
    # a folder name, never a path: runs/<name> stays inside runs/
    name: str = "run"
    env: EnvConfig = Field(default_factory=EnvConfig)
    network: NetworkConfig = Field(default_factory=NetworkConfig)
    agent: AgentConfig = Field(default_factory=AgentConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    # Task-specific settings, validated by the task itself (see validate_section).
    task: dict[str, Any] = Field(default_factory=dict)
    # Exploration guided by a scripted policy of the world (null: none; see GuideConfig). Left out of
    # the saved config when null.
    guide: GuideConfig | None = None
    # Learning from the world's shield (null: none; see ShieldConfig). Left out of the saved config when null.
    shield: ShieldConfig | None = None
    # Training defenses (null: none; the schema is registered by pixelpilot.robustness.defenses).
    # Left out of the saved config when null, so runs without one keep byte-identical config.yaml.
    defense: Any = None
    # Learning in a world model's imagination (null: none; the schema is registered by
    # pixelpilot.dreams.learned). Left out of the saved config when null, like defense.
    dream: Any = None

    @field_validator("defense", "dream", mode="before")
    @classmethod
    def _registered(cls, v: Any, info) -> Any:
        if v is None:
            return None
        model = SECTIONS.get(info.field_name)
        if model is None:
            raise ValueError(f"the {info.field_name} section is not available here; remove it")
        if isinstance(v, model):
            return v
        try:
            return model.model_validate(v)
        except ValidationError as exc:
            raise ValueError(_nested_error(exc)) from None

    @model_serializer(mode="wrap")
    def _omit_unset_sections(self, handler):
        data = handler(self)
        if isinstance(data, dict):
            for name in ("guide", "shield", "defense", "dream"):
                if data.get(name, 0) is None:
                    del data[name]
                elif isinstance(getattr(self, name), BaseModel):
                    data[name] = getattr(self, name).model_dump(mode="json")
        return data

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        if not re.fullmatch(RUN_NAME, v) or ".." in v:
            raise ValueError("a run's name is a folder name in runs/, not a path: letters, digits, '.', '-', '_' "
                             "(at most 100, no '..'), e.g. cartpole-2")
        return v

    @model_validator(mode="after")
    def _check(self) -> RunConfig:
        self.env._frame_stack = self.replay.frame_stack
        # reward, shaping and task values live in free-form mappings the schema's types do not reach
        for where, value in (("env.kwargs", self.env.kwargs), ("env.eval_kwargs", self.env.eval_kwargs),
                             ("task", self.task)):
            bad = first_non_finite(value, where)
            if bad is not None:
                raise ValueError(f"{bad} is NaN or infinite; no reward, shaping or task value can be, give a "
                                 "finite number")
        if self.agent.algo == "dqn" and self.agent.batch_size > self.replay.capacity:
            raise ValueError(f"agent.batch_size={self.agent.batch_size} is more than replay.capacity="
                             f"{self.replay.capacity}: no batch could ever be sampled; lower the batch size or raise "
                             "the capacity")
        if self.agent.exploration_final_eps > self.agent.exploration_initial_eps:
            raise ValueError("agent.exploration_final_eps must be <= agent.exploration_initial_eps")
        if self.agent.algo == "pqn" and self.env.num_envs * self.agent.num_steps < self.agent.num_minibatches:
            raise ValueError(f"agent.num_minibatches={self.agent.num_minibatches} is more than the "
                             f"{self.env.num_envs * self.agent.num_steps} transitions of a PQN rollout "
                             "(env.num_envs x agent.num_steps); use fewer minibatches or more envs/steps")
        if self.agent.algo == "pqn" and (self.agent.terminal_memory > 0) != (self.agent.terminal_samples > 0):
            raise ValueError("agent.terminal_memory and agent.terminal_samples go together (a memory and the samples "
                             "each minibatch takes from it); set both > 0, or both 0 for plain PQN")
        if self.agent.algo != "pqn" and self.agent.precision != "float32":
            raise ValueError(f"agent.precision={self.agent.precision} is PQN's (agent.algo: pqn); DQN trains in "
                             "float32: remove it or set agent.precision: float32")
        margin_from_shield = self.shield is not None and self.shield.margin
        if self.agent.demo_loss_weight > 0 and self.guide is None and not margin_from_shield:
            raise ValueError("agent.demo_loss_weight > 0 needs a guide: section or shield.margin: true (the margin "
                             "loss applies to their transitions); add one or set agent.demo_loss_weight: 0")
        if self.shield is not None:
            self._check_shield(self.shield)
        return self

    def _check_shield(self, shield: ShieldConfig) -> None:
        if self.agent.algo != "dqn":
            raise ValueError("shield: learning from a shield is the DQN's (its collector stores the overrides); "
                             "set agent.algo: dqn or remove the shield section")
        if shield.margin and shield.store != "executed":
            raise ValueError("shield.margin: true needs shield.store: executed (the margin loss raises the stored "
                             "action); set store: executed or margin: false")
        if shield.margin and self.agent.demo_loss_weight <= 0:
            raise ValueError("shield.margin: true needs agent.demo_loss_weight > 0 (the margin loss's weight; "
                             "DQfD: 1.0); set it or margin: false")
