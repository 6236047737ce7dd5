# Status (2026-12-23): validation success 0.9 at 11-13k env steps, 5.9x sooner in wall clock than
# configs/navigation.yaml's DQN (goal 5x: met; BENCHMARKS.md "Time to solve navigation", benchmarks/run_all.py
# --only solve-navigation); test success 0.937 / 0.923 / 0.930 (seeds 0-2, the task,
# 300 test episodes; no collisions). The values below that differ from CleanRL's were picked by tuning runs
# (BENCHMARKS "PQN on navigation"): a guide with the margin loss (as the DQN config), the symmetries (as the
# DQN config), 8 epochs, epsilon kept at 0.1, and a memory of episode ends (PQN keeps no replay of a rare crash).
# Navigation (paper 001) with PQN (agent.algo: pqn; Gallici et al. 2024, "purejaxql Atari": the paper's own
# code's config/alg/pqn_atari.yaml, for the values it cites; CleanRL's pqn_atari_envpool.py sets others): the world and its shaping are configs/navigation.yaml's. A DQN moves the blue agent to the green goal past red obstacles, on
# layouts it has never seen (layout seeds split three ways: train / val for the periodic evaluation
# and best checkpoint / test for the report). Trains on 2 CPU cores in minutes; the 84x84 world of
# the env's defaults is configs/navigation-84.yaml. Departures from the paper, and values it does not
# give, are noted.
name: navigation-pqn
env:
  id: pixelpilot/Navigation-v0
  num_envs: 128                 # PQN learns from many parallel envs (purejaxql Atari: 128)
  vectorization: native         # numpy batch, frames identical to the OpenCV env; torch: the same batch as
                                # tensors on train.device, rollouts kept there (README "PQN on the device")
  kwargs:
    size: 16                    # env default 84 (12x12 grid, 7 px cells); 16x16 with an 8x8 grid keeps 2 px per
    grid: 8                     # cell and trains ~20x faster per update on 2 CPU cores (BENCHMARKS.md)
    actions: 4
    obstacles: [2, 4]           # rectangles per layout
    obstacle_cells: [1, 2]      # their width and height in cells
    min_goal_distance: 3
    max_steps: 32
    move_reward: -1.0           # paper Table 1
    collision_reward: -300.0    # paper Table 1
    goal_reward: 25.0           # paper Table 1
    layout_split: train
    shaping: 10.0               # not in the paper: potential-based shaping (policy-invariant, Ng et al. 1999);
    shaping_gamma: 0.9          # = agent.gamma. Returns in logs and every evaluation use Table 1 rewards only
  eval_kwargs:
    shaping: 0.0
    layout_split: val           # periodic evaluation on held-out layouts (the report uses the test split)
network:
  name: conv                    # not the paper's net: no max-pool (keeps each 2 px cell's place), as the DQN
  layers: [[8, 3, 1, 1], [16, 3, 2, 1]]  # config's but a quarter as wide (PQN makes many more steps): 0.39x the
  fc_size: 128                  # multiply-adds of [[16,...],[32,...]], which it replaced (validation 0.9 in 13.8 s
                                # against 18.6 s, 6 tuning seeds; 4 channels first took longer; BENCHMARKS "PQN
                                # on navigation"); a 2x2 stride-2 "one feature per cell" net plateaued at 0.8
  layer_norm: true              # PQN: LayerNorm after every hidden layer instead of a target network
agent:
  algo: pqn
  dueling: true
  gamma: 0.9                    # as configs/navigation.yaml (paths <= ~14 moves)
  reward_scale: 0.1             # as configs/navigation.yaml
  q_lambda: 0.65                # CleanRL
  num_steps: 16                 # purejaxql Atari: 32 steps x 128 envs; 16 x 128 here
  num_minibatches: 16           # purejaxql Atari: 32 minibatches of 128; 16 of 128 here (4 of 256 did not learn)
  update_epochs: 8              # purejaxql Atari: 2; 8 here (128 updates per rollout; 4 took ~2x the steps to 0.9)
  learning_rate: 5.0e-4         # purejaxql Atari: 2.5e-4 (RAdam); Adam here
  anneal_lr: true               # CleanRL
  loss: huber                   # CleanRL: mse; with the -300 crash (x0.1) mse did not learn here (measured)
  max_grad_norm: 10.0           # CleanRL
  terminal_memory: 4096         # not in PQN: the last 4,096 episode ends (crashes, goals; target = reward alone,
  terminal_samples: 64          # never stale) and 64 of them in each minibatch of 128. Tuned on seeds 10-11:
                                # validation 0.9 at 10k steps (was 20-30k); 16 or 32 samples: 18k / 12-14k,
                                # 128: 14-20k (BENCHMARKS "PQN on navigation"). PQN drops a rollout after its
                                # epochs, so a rare crash was seen ~8 times; DQN replays it ~16 times
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.1    # CleanRL: 0.01-0.05; 0.02 reached 0.9 ~5k steps later (one run each: noise)
  exploration_fraction: 0.15    # purejaxql Atari: 0.1
  demo_loss_weight: 1.0         # DQfD's margin loss on the guide's transitions (as configs/navigation.yaml)
  demo_margin: 0.8
  symmetry_augment: true        # each minibatch sample turned by one of the picture's 8 symmetries
  symmetry_average: true        # act on the Q-values averaged over the 8 turned pictures (README "Symmetries")
guide:                          # not in the PQN paper: the world's BFS shortest path takes half the actions at
  policy: shortest_path         # first, annealed to none by 60k env steps (as configs/navigation.yaml's guide)
  initial_fraction: 0.5
  final_fraction: 0.0
  fraction_steps: 60000
replay:
  capacity: 100000
train:
  total_timesteps: 100000      # PQN trades sample efficiency for speed: more steps, far less time each
  seed: 0
  device: cpu
  torch_threads: 1
  save_replay: never
  log_interval: 2000
  checkpoint_interval: 20000
eval:
  episodes: 100
  interval: 5000
task:
  eval_episodes: 300            # final evaluation on test layouts
  table2_block: 100             # paper Table 2: mean reward per 100 episodes
  dream:                        # used with --dream (pixelpilot.dreams.schedule.DreamConfig)
    start_steps: 5000           # first sleep after 5k real steps
    wake_steps: 5000            # then one sleep phase per 5k real steps
    sleep_ratio: 1.0            # dream steps per real step
    refresh_every: 2            # refit the dream model every 2nd sleep phase on the real frames so far
    fit_steps: 300
    refresh_steps: 100
    frames: 2000
    pool_size: 128
    num_envs: 4
    learning_starts: 1000
    diffusion:
      image_size: 16            # the world's own resolution (other settings: DiffusionConfig defaults)
