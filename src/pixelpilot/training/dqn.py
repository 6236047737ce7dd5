"""DQN's run loop: ``train_dqn(run, envs)``, top to bottom as CleanRL's ``dqn_atari.py`` reads.

Each vector step: act (at random until ``learning_starts``, then epsilon-greedy; a ``guide:`` takes
some sub-envs over), step the envs (the collector stores the true transitions in replay, whatever
the autoreset mode), sync the target every ``target_update_interval`` env steps, train
``gradient_steps`` batches every ``train_freq`` vector steps, then whatever the run has due: a
sleep phase (dreams), a progress row, a periodic evaluation, a checkpoint.
:class:`~pixelpilot.training.services.RunServices` does the run's part (counters, logs,
evaluations, checkpoints, resume); the learning is here.
"""

from __future__ import annotations

from pixelpilot.agents.dqn import DQNLearner
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.training.collector import Collector
from pixelpilot.training.guide import apply_guide
from pixelpilot.training.services import RunServices, TrainResult
from pixelpilot.training.step import UpdateClock, training_round


def train_dqn(run: RunServices, envs) -> TrainResult:
    """Train a :class:`~pixelpilot.agents.dqn.DQNLearner` on ``envs`` (a vector env) for
    ``train.total_timesteps`` env steps."""
    cfg, c, sleep = run.cfg, run.counters, run.hooks.sleep
    ac, rc, total = cfg.agent, cfg.replay, cfg.train.total_timesteps
    learner = DQNLearner(envs.single_observation_space, envs.single_action_space, ac, cfg.network, run.device)
    settings = ReplaySettings.from_config(rc, ac, envs.num_envs, seed=cfg.train.seed + 1)
    replay = ReplayBuffer(envs.single_observation_space, settings, verbose=not run.quiet)
    guide, augment = run.extras(envs, learner)
    with run.begin(learner, replay):   # resumed from the last checkpoint, or a new run's folder
        clock = UpdateClock(ac, ac.learning_starts, c.target_syncs)
        collector = Collector(envs, replay, cfg.shield)   # cfg.shield: how the world's shield's overrides are stored
        # what updates sample: the replay, or (dreams) the replay mixed with imagined transitions
        source = run.hooks.replay_view(replay) if run.hooks.replay_view is not None else replay
        collector.reset(seed=run.env_seed)
        while c.env_steps < total:
            epsilon = run.epsilon_at(c.env_steps)
            beta = rc.beta0 + (1.0 - rc.beta0) * min(1.0, c.env_steps / total)  # prioritized: annealed to 1
            transform = run.hooks.transform_at(c.env_steps)
            # act
            if c.env_steps < ac.learning_starts:
                actions = run.rng.integers(0, learner.n_actions, size=envs.num_envs)
            else:
                actions = learner.act(collector.obs, epsilon, run.rng)
            actions, demo = apply_guide(guide, actions, c.env_steps, run.rng)
            # step the envs and store the transitions
            step = collector.step(actions, demo)
            env_steps, vector_steps = c.env_steps + step.n_real, c.vector_steps + 1
            # sync the target and train when due
            if clock.sync_due(env_steps):
                learner.update_target()
                c.target_syncs = clock.target_syncs
            updates = []
            if clock.train_due(env_steps, vector_steps, len(replay)):
                updates = list(training_round(learner, source, ac.gradient_steps, ac.batch_size, beta, transform,
                                              augment))
            run.count(step, updates)
            if sleep is not None and c.env_steps < total and sleep.due(c.env_steps):
                run.sleep(replay, epsilon)   # a dream phase: the learner trains in the dream worlds
            # log, evaluate and checkpoint when due
            run.log_when_due(epsilon)
            run.evaluate_when_due()
            run.checkpoint_when_due()
        return run.finish()


__all__ = ["train_dqn"]
