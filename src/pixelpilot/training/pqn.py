"""PQN training: the run loop of :class:`~pixelpilot.training.loop.Trainer` (logs, periodic evaluation,
checkpoints, resume) with rollouts instead of a replay buffer.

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

from typing import Any

import numpy as np
import torch

from pixelpilot.agents.pqn import PQNLearner
from pixelpilot.core import batch as B
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import is_device_batch
from pixelpilot.training.collector import StepResult
from pixelpilot.training.device_rollout import DeviceRollout
from pixelpilot.training.loop import TRAINERS, Trainer

VALUE_CHUNK = 4096  # next observations valued per forward pass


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


class PQNTrainer(Trainer):
    """Trainer with a PQNLearner and a rollout in place of the DQN learner and its replay; on a device
    batch (``env.vectorization: torch``) a :class:`~pixelpilot.training.device_rollout.DeviceRollout`,
    stepped a whole rollout at a time with actions chosen on the device."""

    def _make_learner(self, device) -> PQNLearner:
        if self.hooks.sleep is not None:
            raise PixelpilotError("agent.algo=pqn has no replay for sleep (dream) phases; train dreams with "
                                  "agent.algo=dqn")
        envs = self.envs
        return PQNLearner(envs.single_observation_space, envs.single_action_space, self.cfg.agent, self.cfg.network,
                          device)

    def _make_replay(self, quiet: bool) -> Rollout | DeviceRollout:
        ac = self.cfg.agent
        self.terminal = TerminalMemory(ac.terminal_memory) if ac.terminal_memory > 0 else None
        self.on_device = is_device_batch(self.envs)
        if self.on_device:
            if self.envs.device != self.learner.device:
                raise PixelpilotError(f"the torch batch is on {self.envs.device}, the network on {self.learner.device}; "
                                      "build both on train.device")
            return DeviceRollout(self.envs, ac.num_steps)
        return Rollout()

    def _make_collector(self):
        return self.replay if self.on_device else super()._make_collector()

    def evaluation_ready(self) -> bool:
        return self.learned  # the step that ended a rollout: the weights just changed

    def _advance(self, epsilon: float) -> tuple[StepResult, list]:
        """One vector step into the rollout (the guide's actions where one is configured); the updates
        once it is full (or the budget is spent). On a device batch, a whole rollout."""
        if self.on_device:
            return self._advance_device(epsilon)
        actions = self.learner.act(self.collector.obs, epsilon, self.rng)
        demo = None
        if self.guide is not None:
            actions, demo = self.guide.apply(actions, self.c.env_steps, self.rng)
        step = self.collector.step(actions, demo)
        done = self.c.env_steps + step.n_real >= self.cfg.train.total_timesteps
        full = len(self.replay) >= self.cfg.agent.num_steps
        return step, self._learn() if full or (done and len(self.replay)) else []

    def _advance_device(self, epsilon: float) -> tuple[StepResult, list]:
        """``agent.num_steps`` vector steps (fewer where the budget ends sooner) with actions, guide
        draws and episode counts on the device, then the updates. Epsilon and the guide's fraction
        follow the env steps as a host rollout's would, counting every env every step (the reset
        steps of next-step autoreset are counted once the rollout is in)."""
        ro, n = self.replay, self.envs.num_envs
        remaining = self.cfg.train.total_timesteps - self.c.env_steps
        steps = min(self.cfg.agent.num_steps, max(1, -(-remaining // n)))
        for t in range(steps):
            at = self.c.env_steps + t * n
            actions = self.learner.act_tensor(ro.current, epsilon if t == 0 else self.epsilon_at(at))
            demo = None
            if self.guide is not None:
                actions, demo = self.guide.apply(actions, at, self.rng)
            ro.step(actions, demo)
        result = ro.finished()
        return result, self._learn_device()

    def _set_learning_rate(self) -> None:
        ac = self.cfg.agent
        if ac.anneal_lr:
            frac = max(0.0, 1.0 - self.c.env_steps / self.cfg.train.total_timesteps)
            self.learner.set_learning_rate(ac.learning_rate * frac)

    def _next_values(self, flat_next, count: int) -> torch.Tensor:
        return torch.cat([self.learner.max_q(B.take(flat_next, slice(i, i + VALUE_CHUNK)))
                          for i in range(0, count, VALUE_CHUNK)])

    def _learn(self) -> list:
        """Q(lambda) targets on the rollout, then the epochs of minibatch updates; drops the rollout."""
        ro, ac, lr = self.replay, self.cfg.agent, self.learner
        self._set_learning_rate()
        T, N = len(ro), len(ro.rewards[0])
        values = self._next_values(B.concat(ro.next_obs), T * N).view(T, N)
        dev = values.device
        term = torch.as_tensor(np.stack(ro.terminated), device=dev)
        end = term | torch.as_tensor(np.stack(ro.truncated), device=dev)
        returns = lr.targets(torch.as_tensor(np.stack(ro.rewards), device=dev), values, term, end).view(-1)
        obs, actions = B.concat(ro.obs), torch.as_tensor(np.concatenate(ro.actions), device=dev)
        rows = np.flatnonzero(np.concatenate(ro.valid))
        # the guide's flags, where the margin loss reads them
        flagged = ro.demo and ac.demo_loss_weight > 0
        demo = torch.as_tensor(np.concatenate(ro.demo), device=dev) if flagged else None
        infos = self._epochs(obs, actions, returns, rows, np.concatenate(ro.terminated), demo)
        ro.clear()
        return infos

    def _learn_device(self) -> list:
        """:meth:`_learn` on a device rollout: the same targets and epochs, the observations indexed where
        they are; the rows' masks come from :meth:`DeviceRollout.finished`'s one copy (the minibatches are
        drawn on the host, as for a host rollout). Call it after ``finished()``."""
        ro, ac, lr = self.replay, self.cfg.agent, self.learner
        self._set_learning_rate()
        T, N = len(ro), ro.num_envs
        obs_all = ro.obs[:T + 1]
        values = self._next_values(obs_all[1:].reshape(T * N, *obs_all.shape[2:]), T * N).view(T, N)
        term = ro.terminated[:T]
        returns = lr.targets(ro.rewards[:T], values, term, term | ro.truncated[:T]).view(-1)
        obs = obs_all[:T].reshape(T * N, *obs_all.shape[2:])
        rows = np.flatnonzero(ro.host_valid.reshape(-1))   # copied by finished(), with the episodes
        demo = ro.demo[:T].reshape(-1) if ro.has_demo and ac.demo_loss_weight > 0 else None
        infos = self._epochs(obs, ro.actions[:T].reshape(-1), returns, rows, ro.host_terminated.reshape(-1), demo)
        ro.clear()
        return infos

    def _epochs(self, obs, actions: torch.Tensor, returns: torch.Tensor, rows: np.ndarray, terminated: np.ndarray,
                demo: torch.Tensor | None) -> list:
        """``update_epochs`` passes over the rollout's real rows (``rows``, flat indices) in shuffled
        minibatches, each joined by remembered episode ends (``agent.terminal_memory``)."""
        ac, lr, dev = self.cfg.agent, self.learner, returns.device
        on_device = self.on_device   # the observations are tensors: indexed with device indices
        size = max(1, -(-rows.size // ac.num_minibatches))
        transform = self.hooks.transform_at(self.c.env_steps)
        mem = self.terminal
        if mem is not None:
            ended = rows[terminated[rows]]
            if ended.size:
                te = torch.as_tensor(ended, device=dev)
                mem.add(B.take(obs, te if on_device else ended), actions[te], returns[te])
        infos = []
        for _ in range(ac.update_epochs):
            perm = self.rng.permutation(rows)
            for i in range(0, perm.size, size):
                mb = perm[i:i + size]
                t = torch.as_tensor(mb, device=dev)
                mb_obs, mb_actions, mb_returns = B.take(obs, t if on_device else mb), actions[t], returns[t]
                mb_demo = None if demo is None else demo[t]
                if mem is not None and mem.size:  # agent.terminal_memory: remembered episode ends join
                    m_obs, m_act, m_ret = mem.sample(ac.terminal_samples, self.rng)
                    mb_obs = B.concat([mb_obs, m_obs])
                    mb_actions = torch.cat([mb_actions, torch.as_tensor(m_act, device=dev)])
                    mb_returns = torch.cat([mb_returns, torch.as_tensor(m_ret, device=dev)])
                    if mb_demo is not None:
                        mb_demo = torch.cat([mb_demo, torch.zeros(len(m_act), dtype=torch.bool, device=dev)])
                if self.augment is not None:  # agent.symmetry_augment: each sample turned, its target kept
                    mb_obs, mb_actions = self.augment.samples(mb_obs, mb_actions)
                infos.append(lr.update(mb_obs, mb_actions, mb_returns, transform, demo=mb_demo))
        return infos


__all__ = ["PQNTrainer", "Rollout", "TerminalMemory"]

TRAINERS["pqn"] = PQNTrainer
