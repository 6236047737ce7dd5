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
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pixelpilot.agents.pqn import PQNLearner
from pixelpilot.core import batch as B
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.training.collector import StepResult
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
    it stays exact however the policy changes. Not checkpointed: a resumed run starts it empty."""

    def __init__(self, capacity: int):
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.obs: Any = None
        self.actions = np.zeros(capacity, np.int64)
        self.targets = np.zeros(capacity, np.float32)

    def add(self, obs, actions: np.ndarray, targets: np.ndarray) -> None:
        if self.obs is None:
            self.obs = B.map_obs(lambda v: np.zeros((self.capacity, *v.shape[1:]), v.dtype), obs)
        n = len(actions)
        keep = np.arange(max(0, n - self.capacity), n)          # more than fit: the last ones
        at = (self.pos + np.arange(keep.size)) % self.capacity
        if isinstance(self.obs, dict):
            for k, v in self.obs.items():
                v[at] = obs[k][keep]
        else:
            self.obs[at] = obs[keep]
        self.actions[at], self.targets[at] = np.asarray(actions)[keep], np.asarray(targets)[keep]
        self.pos, self.size = (self.pos + keep.size) % self.capacity, min(self.size + keep.size, self.capacity)

    def sample(self, k: int, rng: np.random.Generator) -> tuple[Any, np.ndarray, np.ndarray]:
        rows = rng.integers(0, self.size, k)
        return B.take(self.obs, rows), self.actions[rows], self.targets[rows]


class PQNTrainer(Trainer):
    """Trainer with a PQNLearner and a rollout in place of the DQN learner and its replay."""

    def _make_learner(self, device) -> PQNLearner:
        if self.hooks.sleep is not None:
            raise PixelpilotError("agent.algo=pqn has no replay for sleep (dream) phases; train dreams with "
                                  "agent.algo=dqn")
        envs = self.envs
        return PQNLearner(envs.single_observation_space, envs.single_action_space, self.cfg.agent, self.cfg.network,
                          device)

    def _make_replay(self, quiet: bool) -> Rollout:
        ac = self.cfg.agent
        self.terminal = TerminalMemory(ac.terminal_memory) if ac.terminal_memory > 0 else None
        return Rollout()

    def _advance(self, epsilon: float) -> tuple[StepResult, list]:
        """One vector step into the rollout (the guide's actions where one is configured); the updates
        once it is full (or the budget is spent)."""
        actions = self.learner.act(self.collector.obs, epsilon, self.rng)
        demo = None
        if self.guide is not None:
            actions, demo = self.guide.apply(actions, self.c.env_steps, self.rng)
        step = self.collector.step(actions, demo)
        done = self.c.env_steps + step.n_real >= self.cfg.train.total_timesteps
        full = len(self.replay) >= self.cfg.agent.num_steps
        return step, self._learn() if full or (done and len(self.replay)) else []

    def _learn(self) -> list:
        """Q(lambda) targets on the rollout, then the epochs of minibatch updates; drops the rollout."""
        ro, ac, lr = self.replay, self.cfg.agent, self.learner
        if ac.anneal_lr:
            lr.set_learning_rate(ac.learning_rate * max(0.0, 1.0 - self.c.env_steps / self.cfg.train.total_timesteps))
        T, N = len(ro), len(ro.rewards[0])
        flat_next = B.concat(ro.next_obs)
        values = torch.cat([lr.max_q(B.take(flat_next, slice(i, i + VALUE_CHUNK)))
                            for i in range(0, T * N, VALUE_CHUNK)]).view(T, N)
        dev = values.device
        term = torch.as_tensor(np.stack(ro.terminated), device=dev)
        end = term | torch.as_tensor(np.stack(ro.truncated), device=dev)
        returns = lr.targets(torch.as_tensor(np.stack(ro.rewards), device=dev), values, term, end).view(-1)
        obs, actions = B.concat(ro.obs), torch.as_tensor(np.concatenate(ro.actions), device=dev)
        rows = np.flatnonzero(np.concatenate(ro.valid))
        # the guide's flags, where the margin loss reads them
        flagged = ro.demo and ac.demo_loss_weight > 0
        demo = torch.as_tensor(np.concatenate(ro.demo), device=dev) if flagged else None
        size = max(1, -(-rows.size // ac.num_minibatches))
        transform = self.hooks.transform_at(self.c.env_steps)
        mem = self.terminal
        if mem is not None:
            ended = rows[np.concatenate(ro.terminated)[rows]]
            if ended.size:
                te = torch.as_tensor(ended, device=dev)
                mem.add(B.take(obs, ended), actions[te].cpu().numpy(), returns[te].cpu().numpy())
        infos = []
        for _ in range(ac.update_epochs):
            perm = self.rng.permutation(rows)
            for i in range(0, perm.size, size):
                mb = perm[i:i + size]
                t = torch.as_tensor(mb, device=dev)
                mb_obs, mb_actions, mb_returns = B.take(obs, mb), actions[t], returns[t]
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
        ro.clear()
        return infos


__all__ = ["PQNTrainer", "Rollout", "TerminalMemory"]

TRAINERS["pqn"] = PQNTrainer
