# Navigation (paper 001): a DQN moves the blue agent to the green goal past red obstacles, on
# layouts it has never seen (evaluation uses the odd layout seeds, training the even ones).
# Departures from the paper, and values it does not give, are noted.
name: navigation
env:
  id: pixelpilot/Navigation-v0
  num_envs: 8
  vectorization: native         # numpy batch, frames identical to the OpenCV env
  kwargs:
    size: 24                    # world default 84x84; 24x24 (2 px per cell) holds the same state and the
                                # paper's conv network trains ~25x faster on 2 CPU cores (BENCHMARKS.md)
    grid: 12
    actions: 4
    obstacles: [3, 6]
    obstacle_cells: [1, 3]
    min_goal_distance: 3
    max_steps: 50
    move_reward: -1.0           # paper Table 1
    collision_reward: -300.0    # paper Table 1
    goal_reward: 25.0           # paper Table 1
    layout_split: train
    shaping: 1.0                # not in the paper: potential-based shaping (policy-invariant, Ng et al. 1999),
    shaping_gamma: 0.97         # = agent.gamma; logged returns and all evaluations use Table 1 rewards only
  eval_kwargs:
    shaping: 0.0
    layout_split: val           # periodic evaluation on held-out layouts (the report uses the test split)
network:
  name: navigation              # paper 2.2: 2 x [Conv -> ReLU -> MaxPool -> Dropout] + FC
  filters: [16, 32]             # not given in the paper
  fc_size: 256
  dropout: 0.1                  # not given in the paper
agent:
  double: true
  dueling: true
  n_step: 3
  gamma: 0.97
  reward_scale: 0.01            # targets in units of 100 reward: the -300 crash is -3
  learning_rate: 5.0e-4
  batch_size: 32
  learning_starts: 2000
  train_freq: 1                 # one update per vector step = every 8 env steps
  gradient_steps: 1
  target_update_interval: 2000
  loss: huber
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.02
  exploration_fraction: 0.3
replay:
  capacity: 100000
train:
  total_timesteps: 150000
  seed: 0
  device: cpu
  torch_threads: 1
  save_replay: never
  log_interval: 5000
  checkpoint_interval: 25000
eval:
  episodes: 100
  interval: 10000
