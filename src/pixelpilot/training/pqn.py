"""PQN's run loop: ``train_pqn(run, envs)``, beside DQN's: rollouts instead of a replay buffer, and the
same run services (logs, periodic evaluation, checkpoints, resume: training/services.py).

Each vector step's transitions go into a :class:`Rollout` (the collector hands them over as it would
to a replay, with the true final observations and gymnasium's next-step reset steps masked out);
a ``guide:`` replaces some actions by a scripted policy's, as for DQN, and flags them for DQfD's
margin loss (``agent.demo_loss_weight``); every ``agent.num_steps`` vector steps the rollout becomes
Q(lambda) targets and ``update_epochs`` passes of ``num_minibatches`` minibatches
(:class:`~pixelpilot.agents.pqn.PQNLearner`), then is dropped; ``agent.terminal_memory`` keeps its
episode-ending transitions (:class:`TerminalMemory`) for later minibatches. A checkpoint holds the network, the
optimizer and the counters; a run killed mid-rollout resumes with a fresh rollout (environments
cannot be checkpointed).

On a device batch (``env.vectorization: torch``: the navigation world's tensors on ``train.device``)
a rollout stays on the device from the actions to the updates (training/device_rollout.py): per vector
step nothing waits on the host, and per rollout one small copy (the real rows' and terminations' masks,
the finished episodes) comes back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from pixelpilot.agents.dqn import ObsTransform
from pixelpilot.agents.pqn import PQNLearner
from pixelpilot.config import AgentConfig
from pixelpilot.core import batch as B
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import is_device_batch
from pixelpilot.training.augment import Augment
from pixelpilot.training.collector import Collector, StepResult
from pixelpilot.training.device_rollout import DeviceRollout
from pixelpilot.training.guide import Guide, apply_guide
from pixelpilot.training.services import RunServices, TrainResult

# next observations valued per forward pass: on a CPU a chunk whose activations stay in cache (an Atari
# rollout's 1,024 stacks at once spill them to memory); an accelerator takes the large chunk. The values
# are the same to the bit either way for every PQN config (docs/experiments/atari.md)
VALUE_CHUNK = {"cpu": 256}
VALUE_CHUNK_DEFAULT = 4096


class Rollout:
    """One rollout of transitions, [T, N], filled through the replay interface the collector uses."""

    def __init__(self):
        self.obs: list[Any] = []
        self.next_obs: list[Any] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []
        self.terminated: list[np.ndarray] = []
        self.truncated: list[np.ndarray] = []
        self.valid: list[np.ndarray] = []
        self.demo: list[np.ndarray] = []   # the envs whose action came from the guide: (none without one)

    def add(self, obs, actions, rewards, next_obs, terminated, truncated, mask=None, demo=None) -> None:
        n = len(actions)
        self.obs.append(B.copy(obs))
        self.next_obs.append(B.copy(next_obs))
        self.actions.append(np.asarray(actions, np.int64).copy())
        self.rewards.append(np.asarray(rewards, np.float32).copy())
        self.terminated.append(np.asarray(terminated, bool).copy())
        self.truncated.append(np.asarray(truncated, bool).copy())
        self.valid.append(np.ones(n, bool) if mask is None else np.asarray(mask, bool).copy())
        if demo is not None:
            self.demo.append(np.asarray(demo, bool).copy())

    def __len__(self) -> int:
        return len(self.rewards)

    def clear(self) -> None:
        self.__init__()


class TerminalMemory:
    """The last ``capacity`` transitions that terminated an episode (``agent.terminal_memory``): an
    observation, its action and its target, which for a termination is the (scaled) reward alone, so
    it stays exact however the policy changes. Kept as the rollout keeps them (numpy arrays, or tensors
    on the device of a device rollout). Not checkpointed: a resumed run starts it empty."""

    def __init__(self, capacity: int):
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.obs: Any = None
        self.actions: Any = None
        self.targets: Any = None
        self.device: torch.device | None = None   # None: numpy storage

    def _allocate(self, obs) -> None:
        leaf = next(iter(obs.values())) if isinstance(obs, dict) else obs
        cap = self.capacity
        if isinstance(leaf, torch.Tensor):
            dev = self.device = leaf.device
            self.obs = B.map_obs(lambda v: torch.zeros((cap, *v.shape[1:]), dtype=v.dtype, device=dev), obs)
            self.actions = torch.zeros(cap, dtype=torch.long, device=dev)
            self.targets = torch.zeros(cap, dtype=torch.float32, device=dev)
        else:
            self.obs = B.map_obs(lambda v: np.zeros((cap, *v.shape[1:]), v.dtype), obs)
            self.actions, self.targets = np.zeros(cap, np.int64), np.zeros(cap, np.float32)

    def _rows(self, rows: np.ndarray) -> Any:
        return rows if self.device is None else torch.as_tensor(rows, device=self.device)

    def _values(self, x: Any) -> Any:
        if self.device is None:
            return x.cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        return torch.as_tensor(x, device=self.device)

    def add(self, obs, actions, targets) -> None:
        if self.obs is None:
            self._allocate(obs)
        n = len(actions)
        keep = np.arange(max(0, n - self.capacity), n)          # more than fit: the last ones
        at = self._rows((self.pos + np.arange(keep.size)) % self.capacity)
        k = self._rows(keep)
        if isinstance(self.obs, dict):
            for name, v in self.obs.items():
                v[at] = obs[name][k]
        else:
            self.obs[at] = obs[k]
        self.actions[at], self.targets[at] = self._values(actions)[k], self._values(targets)[k]
        self.pos, self.size = (self.pos + keep.size) % self.capacity, min(self.size + keep.size, self.capacity)

    def sample(self, k: int, rng: np.random.Generator) -> tuple[Any, Any, Any]:
        rows = self._rows(rng.integers(0, self.size, k))
        return B.take(self.obs, rows), self.actions[rows], self.targets[rows]


class Flat(NamedTuple):
    """A rollout flattened to rows ``t * N + env``: observations, actions and Q(lambda) returns of every
    row, the real rows (flat indices), which rows terminated, and the guide's flags (None: none read)."""

    obs: Any
    actions: torch.Tensor
    returns: torch.Tensor
    rows: np.ndarray
    terminated: np.ndarray
    demo: torch.Tensor | None


@dataclass(frozen=True)
class Minibatches:
    """How the epochs draw: the agent's ``update_epochs`` / ``num_minibatches`` / ``terminal_samples``,
    the run's generator, the terminal memory and the augmentation (each None where off), and whether
    the observations are tensors on the device (indexed with device indices)."""

    agent: AgentConfig
    rng: np.random.Generator
    terminal: TerminalMemory | None
    augment: Augment | None
    on_device: bool


def _next_values(learner: PQNLearner, flat_next, count: int) -> torch.Tensor:
    chunk = VALUE_CHUNK.get(learner.device.type, VALUE_CHUNK_DEFAULT)
    return torch.cat([learner.max_q(B.take(flat_next, slice(i, i + chunk))) for i in range(0, count, chunk)])


def q_lambda(learner: PQNLearner, ro: Rollout, demo_loss: bool) -> Flat:
    """Q(lambda) returns over a host rollout, flattened (``demo_loss``: keep the guide's flags)."""
    T, N = len(ro), len(ro.rewards[0])
    values = _next_values(learner, B.concat(ro.next_obs), T * N).view(T, N)
    dev = values.device
    term = torch.as_tensor(np.stack(ro.terminated), device=dev)
    end = term | torch.as_tensor(np.stack(ro.truncated), device=dev)
    returns = learner.targets(torch.as_tensor(np.stack(ro.rewards), device=dev), values, term, end).view(-1)
    demo = torch.as_tensor(np.concatenate(ro.demo), device=dev) if ro.demo and demo_loss else None
    return Flat(B.concat(ro.obs), torch.as_tensor(np.concatenate(ro.actions), device=dev), returns,
                np.flatnonzero(np.concatenate(ro.valid)), np.concatenate(ro.terminated), demo)


def q_lambda_device(learner: PQNLearner, ro: DeviceRollout, demo_loss: bool) -> Flat:
    """:func:`q_lambda` on a device rollout: the observations indexed where they are; the rows' masks
    come from :meth:`DeviceRollout.finished`'s one copy (call it after ``finished()``)."""
    T, N = len(ro), ro.num_envs
    obs_all = ro.obs[:T + 1]
    values = _next_values(learner, obs_all[1:].reshape(T * N, *obs_all.shape[2:]), T * N).view(T, N)
    term = ro.terminated[:T]
    returns = learner.targets(ro.rewards[:T], values, term, term | ro.truncated[:T]).view(-1)
    demo = ro.demo[:T].reshape(-1) if ro.has_demo and demo_loss else None
    return Flat(obs_all[:T].reshape(T * N, *obs_all.shape[2:]), ro.actions[:T].reshape(-1), returns,
                np.flatnonzero(ro.host_valid.reshape(-1)), ro.host_terminated.reshape(-1), demo)


def epochs(learner: PQNLearner, flat: Flat, mb: Minibatches, transform: ObsTransform | None) -> list:
    """``update_epochs`` passes over the rollout's real rows in shuffled minibatches, each joined by
    remembered episode ends (``agent.terminal_memory``), each sample turned where
    ``agent.symmetry_augment`` asks."""
    ac, mem, dev = mb.agent, mb.terminal, flat.returns.device
    rows, obs, actions, returns = flat.rows, flat.obs, flat.actions, flat.returns
    size = max(1, -(-rows.size // ac.num_minibatches))
    if mem is not None:
        ended = rows[flat.terminated[rows]]
        if ended.size:
            te = torch.as_tensor(ended, device=dev)
            mem.add(B.take(obs, te if mb.on_device else ended), actions[te], returns[te])
    infos = []
    for _ in range(ac.update_epochs):
        perm = mb.rng.permutation(rows)
        for i in range(0, perm.size, size):
            rows_mb = perm[i:i + size]
            t = torch.as_tensor(rows_mb, device=dev)
            mb_obs, mb_actions, mb_returns = B.take(obs, t if mb.on_device else rows_mb), actions[t], returns[t]
            mb_demo = None if flat.demo is None else flat.demo[t]
            if mem is not None and mem.size:  # agent.terminal_memory: remembered episode ends join
                m_obs, m_act, m_ret = mem.sample(ac.terminal_samples, mb.rng)
                mb_obs = B.concat([mb_obs, m_obs])
                mb_actions = torch.cat([mb_actions, torch.as_tensor(m_act, device=dev)])
                mb_returns = torch.cat([mb_returns, torch.as_tensor(m_ret, device=dev)])
                if mb_demo is not None:
                    mb_demo = torch.cat([mb_demo, torch.zeros(len(m_act), dtype=torch.bool, device=dev)])
            if mb.augment is not None:  # agent.symmetry_augment: each sample turned, its target kept
                mb_obs, mb_actions = mb.augment.samples(mb_obs, mb_actions)
            infos.append(learner.update(mb_obs, mb_actions, mb_returns, transform, demo=mb_demo))
    return infos


def device_rollout(run: RunServices, learner: PQNLearner, ro: DeviceRollout, guide: Guide | None,
                   epsilon: float) -> StepResult:
    """``agent.num_steps`` vector steps of a device batch (fewer where the budget ends sooner) with
    actions, guide draws and episode counts on the device. Epsilon and the guide's fraction follow the
    env steps as a host rollout's would, counting every env every step (the reset steps of next-step
    autoreset are counted once the rollout is in)."""
    c, n = run.counters, ro.num_envs
    remaining = run.cfg.train.total_timesteps - c.env_steps
    for t in range(min(run.cfg.agent.num_steps, max(1, -(-remaining // n)))):
        at = c.env_steps + t * n
        with learner.mixed():
            actions = learner.act_tensor(ro.current, epsilon if t == 0 else run.epsilon_at(at))
        ro.step(*apply_guide(guide, actions, at, run.rng))
    return ro.finished()


def train_pqn(run: RunServices, envs) -> TrainResult:
    """Train a :class:`~pixelpilot.agents.pqn.PQNLearner` on ``envs`` (a vector env, or a device batch)
    for ``train.total_timesteps`` env steps."""
    cfg, c = run.cfg, run.counters
    ac, total = cfg.agent, cfg.train.total_timesteps
    if run.hooks.sleep is not None:
        raise PixelpilotError("agent.algo=pqn has no replay for sleep (dream) phases; train dreams with "
                              "agent.algo=dqn")
    learner = PQNLearner(envs.single_observation_space, envs.single_action_space, ac, cfg.network, run.device)
    terminal = TerminalMemory(ac.terminal_memory) if ac.terminal_memory > 0 else None
    on_device = is_device_batch(envs)
    if on_device and envs.device != learner.device:
        raise PixelpilotError(f"the torch batch is on {envs.device}, the network on {learner.device}; "
                              "build both on train.device")
    rollout = DeviceRollout(envs, ac.num_steps) if on_device else Rollout()
    guide, augment = run.extras(envs, learner)
    minibatches = Minibatches(ac, run.rng, terminal, augment, on_device)
    with run.begin(learner):   # resumed from the last checkpoint (a fresh rollout), or a new run's folder
        collector = rollout if on_device else Collector(envs, rollout)
        collector.reset(seed=run.env_seed)
        while c.env_steps < total:
            epsilon = run.epsilon_at(c.env_steps)
            # the rollout: one vector step into it (the guide's actions where one is configured), or on
            # a device batch a whole rollout at once
            if on_device:
                step = device_rollout(run, learner, rollout, guide, epsilon)
            else:
                with learner.mixed():   # agent.precision: the acting forward as the updates' (float32 by default)
                    actions = learner.act(collector.obs, epsilon, run.rng)
                actions, demo = apply_guide(guide, actions, c.env_steps, run.rng)
                step = collector.step(actions, demo)
            updates = []
            ends = c.env_steps + step.n_real >= total
            if on_device or len(rollout) >= ac.num_steps or (ends and len(rollout)):
                # Q(lambda) targets on the full rollout, then epochs of minibatches; the rollout is dropped
                if ac.anneal_lr:
                    learner.set_learning_rate(ac.learning_rate * max(0.0, 1.0 - c.env_steps / total))
                targets = q_lambda_device if on_device else q_lambda
                flat = targets(learner, rollout, ac.demo_loss_weight > 0)
                updates = epochs(learner, flat, minibatches, run.hooks.transform_at(c.env_steps))
                rollout.clear()
            run.count(step, updates)
            # log, evaluate (right after an update: never stale weights, never twice the same) and
            # checkpoint when due
            run.log_when_due(epsilon)
            run.evaluate_when_due(ready=bool(updates))
            run.checkpoint_when_due()
        return run.finish()


__all__ = ["Flat", "Minibatches", "Rollout", "TerminalMemory", "epochs", "q_lambda", "q_lambda_device", "train_pqn"]
