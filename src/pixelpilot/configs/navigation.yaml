# Navigation (paper 001): a DQN moves the blue agent to the green goal past red obstacles, on
# layouts it has never seen (layout seeds split three ways: train / val for the periodic evaluation
# and best checkpoint / test for the report). Trains on 2 CPU cores in minutes; the 84x84 world of
# the env's defaults is configs/navigation-84.yaml. Departures from the paper, and values it does not
# give, are noted.
name: navigation
env:
  id: pixelpilot/Navigation-v0
  num_envs: 4
  vectorization: native         # numpy batch, frames identical to the OpenCV env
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
network:                        # not the paper's 2 x [Conv -> ReLU -> MaxPool -> Dropout] + FC (name: conv_pool,
  name: conv                    # filters [16, 32], dropout 0.1: test success 0.90-0.94 with the symmetries below):
  layers: [[32, 3, 1, 1], [64, 3, 2, 1], [64, 3, 1, 1]]   # no max-pool, so a 2 px cell keeps its place; ~3x the
  fc_size: 256                  # update time. Measured with the symmetries, 3 seeds: BENCHMARKS.md "Navigation: symmetries"
agent:
  double: true
  dueling: true
  n_step: 1
  gamma: 0.9                    # paths are <= ~14 moves: a 10-step horizon learns faster than 0.99 (measured)
  reward_scale: 0.1             # targets in units of 10 reward: Huber (delta 1) then treats the -300 crash as an
                                # outlier and the few-reward gaps between moves in its quadratic range (measured)
  learning_rate: 5.0e-4
  batch_size: 64
  learning_starts: 2000
  train_freq: 1                 # one update per vector step = every 4 env steps
  gradient_steps: 1
  target_update_interval: 2000
  loss: huber
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.02
  exploration_fraction: 0.3
  demo_loss_weight: 1.0         # not in the paper: DQfD's large-margin loss (Hester et al. 2018; lambda 1, margin
  demo_margin: 0.8              # 0.8) on the guide's transitions, so its moves stay greedy where it acted
  symmetry_augment: true        # not in the paper: train on samples turned / mirrored (the grid looks the same
  symmetry_average: true        # every way round) and act on Q averaged over the 8 turned pictures (README "Symmetries")
guide:                          # not in the paper: exploration guided by the world's shortest-path move (BFS on
  policy: shortest_path         # the layout; README "Guided exploration"): half the steps at first, none from 40k
  initial_fraction: 0.5         # on; every evaluation runs the DQN alone. Measured (80k steps, 300 test episodes,
  final_fraction: 0.0           # seeds 0-2): test success 0.82 -> 0.90 (0.87-0.93), validation 0.9 first reached at
  fraction_steps: 40000         # 40-55k steps (BENCHMARKS.md). Remove both for the paper's unguided learner
replay:
  capacity: 100000
train:
  total_timesteps: 80000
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
