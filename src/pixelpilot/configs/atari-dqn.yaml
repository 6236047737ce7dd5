# Atari with the Nature DQN (Mnih et al. 2015) as CleanRL's dqn_atari.py sets it (vwxyzjn/cleanrl,
# cleanrl/dqn_atari.py, read at commit fe8d8a0): every value below is CleanRL's unless its comment says
# otherwise; "2 cores" marks a departure made for this machine. One game per run: --set env.id=ALE/Pong-v5.
# The task (pixelpilot run atari) evaluates with the standard protocol (docs/atari.md).
name: atari-dqn
env:
  id: ALE/Breakout-v5           # CleanRL: BreakoutNoFrameskip-v4; v5 adds sticky actions (p 0.25 per frame,
  kwargs:                       # Machado et al. 2018), the protocol the task evaluates with, and its 108k-frame cap
    frameskip: 1                # AtariPreprocessing skips frames itself (CleanRL: NoFrameskip + MaxAndSkipEnv)
  num_envs: 1                   # CleanRL: num_envs 1
  vectorization: sync
  wrappers:
    - name: gymnasium.wrappers:AtariPreprocessing
      kwargs:
        noop_max: 30            # CleanRL NoopResetEnv(noop_max=30)
        frame_skip: 4           # CleanRL MaxAndSkipEnv(skip=4): the max of the last two frames
        screen_size: 84         # CleanRL ResizeObservation((84, 84))
        grayscale_obs: true     # CleanRL GrayScaleObservation
        scale_obs: false        # frames stay uint8 until the network divides by 255
    - name: pixelpilot.envs.atari:EpisodicLife
      train_only: true          # CleanRL EpisodicLifeEnv; evaluations play whole games
    - name: pixelpilot.envs.atari:FireReset   # CleanRL FireResetEnv (games with FIRE)
    - name: pixelpilot.envs.atari:SignReward
      train_only: true          # CleanRL ClipRewardEnv (np.sign); logged returns are the game's own score
network:
  name: nature                  # CleanRL QNetwork: conv 32x8/4, 64x4/2, 64x3/1, FC 512
  channels_last: true           # a CPU speed-up, not CleanRL's: NHWC conv kernels (last-bit differences)
agent:
  algo: dqn
  double: false                 # CleanRL: plain DQN targets (max of the target network)
  dueling: false
  n_step: 1
  gamma: 0.99                   # CleanRL gamma
  learning_rate: 1.0e-4         # CleanRL learning_rate (Adam)
  adam_eps: 1.0e-8              # CleanRL: torch's Adam default
  batch_size: 32                # CleanRL batch_size
  learning_starts: 80000        # CleanRL learning_starts
  train_freq: 4                 # CleanRL train_frequency
  gradient_steps: 1
  target_update_interval: 1000  # CleanRL target_network_frequency
  tau: 1.0                      # CleanRL tau
  loss: mse                     # CleanRL: F.mse_loss
  max_grad_norm: null           # CleanRL: no gradient clipping
  exploration_initial_eps: 1.0  # CleanRL start_e
  exploration_final_eps: 0.01   # CleanRL end_e
  exploration_fraction: 0.1     # CleanRL exploration_fraction
  eval_epsilon: 0.01            # CleanRL evaluates with epsilon = end_e
replay:
  capacity: 1000000             # CleanRL buffer_size; each 84x84 frame stored once: ~6.6 GiB (the start-up line)
  frame_stack: 4                # CleanRL FrameStack(4); the replay stores each frame once
train:
  total_timesteps: 10000000     # CleanRL total_timesteps (agent steps; 40M frames)
  seed: 1                       # CleanRL seed
  device: auto                  # a GPU where there is one
  torch_threads: 1              # 2 cores: one for the emulator, one for torch
  log_interval: 10000
  checkpoint_interval: 250000
  save_replay: never            # 6.6 GiB per checkpoint; a resumed run refills it
eval:
  episodes: 10                  # CleanRL's eval: 10 episodes
  interval: 250000
  seed: 1000000
