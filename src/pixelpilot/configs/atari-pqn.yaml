# Atari with PQN (Gallici et al. 2024) as CleanRL's pqn_atari_envpool.py sets it (vwxyzjn/cleanrl,
# cleanrl/pqn_atari_envpool.py, read at commit fe8d8a0): EnvPool's batch of the game for training, every
# value below CleanRL's unless its comment says otherwise; "2 cores" marks a departure made for this
# machine. One game per run: --set env.id=ALE/Pong-v5. Evaluations play gymnasium's game (sticky actions,
# 30 no-op starts, 108k frames) through env.wrappers, which preprocess as EnvPool does.
name: atari-pqn
env:
  id: ALE/Breakout-v5           # CleanRL: envpool Breakout-v5
  kwargs:
    frameskip: 1                # the evaluation envs: AtariPreprocessing skips frames itself
  num_envs: 8                   # CleanRL num_envs
  vectorization: envpool
  envpool_kwargs:
    episodic_life: true         # CleanRL envpool.make(episodic_life=True); logs count whole games
    reward_clip: true           # CleanRL envpool.make(reward_clip=True); logs use the game's own score
    num_threads: 1              # 2 cores: EnvPool's C++ threads on one core, torch on the other
    # EnvPool's defaults, as CleanRL keeps them: noop_max 30, frame_skip 4, 84x84 grey, FIRE on reset,
    # repeat_action_probability 0 (no sticky actions in training), max_episode_steps 27000 (108k frames)
  wrappers:                     # the evaluation envs (gymnasium), preprocessed as EnvPool's
    - name: gymnasium.wrappers:AtariPreprocessing
      kwargs: {noop_max: 30, frame_skip: 4, screen_size: 84, grayscale_obs: true, scale_obs: false}
    - name: pixelpilot.envs.atari:FireReset
network:
  name: nature                  # CleanRL QNetwork: conv 32x8/4, 64x4/2, 64x3/1, FC 512 ...
  layer_norm: true              # ... each followed by LayerNorm (here GroupNorm(1, C) on the conv maps: the same
                                # normalisation, per-channel affine instead of per-element); CleanRL also inits
                                # orthogonally (sqrt 2), here torch's default init
  channels_last: true           # a CPU speed-up, not CleanRL's: NHWC conv kernels (last-bit differences)
agent:
  algo: pqn
  gamma: 0.99                   # CleanRL gamma
  q_lambda: 0.65                # CleanRL q_lambda
  learning_rate: 2.5e-4         # CleanRL learning_rate, with RAdam; Adam here (pixelpilot's one optimizer)
  anneal_lr: true               # CleanRL anneal_lr
  num_steps: 128                # CleanRL num_steps (8 envs x 128 = 1024 transitions a rollout)
  num_minibatches: 4            # CleanRL num_minibatches (of 256)
  update_epochs: 4              # CleanRL update_epochs
  loss: mse                     # CleanRL: F.mse_loss
  max_grad_norm: 10.0           # CleanRL max_grad_norm
  exploration_initial_eps: 1.0  # CleanRL start_e
  exploration_final_eps: 0.01   # CleanRL end_e
  exploration_fraction: 0.1     # CleanRL exploration_fraction
  eval_epsilon: 0.01            # as configs/atari-dqn.yaml (CleanRL's PQN script does not evaluate)
  precision: auto               # not CleanRL's (float32): the training forwards in bfloat16 (torch.autocast) where
                                # the CPU or GPU does bfloat16 natively, float32 elsewhere; ~1.8x faster on this
                                # host's AVX512-BF16 (docs/experiments/atari.md). Evaluations stay float32
replay:
  frame_stack: 4                # EnvPool's stack_num 4 (CleanRL's default); PQN keeps no replay
train:
  total_timesteps: 10000000     # CleanRL total_timesteps (agent steps over all envs; 40M frames)
  seed: 1                       # CleanRL seed
  device: auto                  # a GPU where there is one
  torch_threads: 1              # 2 cores: see env.envpool_kwargs.num_threads
  log_interval: 10000
  checkpoint_interval: 250000
eval:
  episodes: 10
  interval: 250000
  seed: 1000000
