# Illumination with the values of paper 000 (Leontaris et al.), for comparison; slow on CPUs.
name: illumination-paper
env:
  id: pixelpilot/Illumination-v0
  num_envs: 1                   # the paper steps one rig
  vectorization: native
  kwargs:
    episode_length: 500      # Table 2 / Procedure 1: 500 steps per episode
    terminate_on_invalid: true  # section IV: "terminated earlier if the agent selects ... an inapplicable transition"
network:
  name: illumination            # Table 2 / Fig. 5: 4 conv layers 16/32/64/128 + one FC layer
  filters: [16, 32, 64, 128]
  fc_size: 128                  # Table 2: 128 FC nodes
agent:
  double: false                 # section III.B.2: Deep Q-learning [1] (Mnih et al.)
  gamma: 0.99                   # Table 2
  learning_rate: 1.0e-4         # not given
  batch_size: 32                # not given
  learning_starts: 500          # not given
  train_freq: 1                 # Procedure 1: one batch per step
  target_update_interval: 5000  # section III.B.3: every 10 episodes = 10 x 500 env steps
  loss: huber                   # Procedure 1: Huber loss, delta 1
  huber_delta: 1.0
  exploration_initial_eps: 1.0  # epsilon-greedy, schedule not given
  exploration_final_eps: 0.05
  exploration_fraction: 0.1
replay:
  capacity: 1000                # Table 2: experience memory 1000
train:
  total_timesteps: 500000       # Table 2: 1000 episodes x 500 steps
  seed: 0
  device: auto
  log_interval: 5000
  checkpoint_interval: 50000
eval:
  episodes: 5
task:
  train_vehicles: [white_sedan, red_hatchback, black_suv]   # section IV: three cars
  unseen_vehicles: [silver_sedan, blue_suv, yellow_compact]
  cache_dir: null               # $PIXELPILOT_CACHE/illumination or ~/.cache/pixelpilot/illumination
  resolution: 224               # section III.B.3: 224x224 colour images
  captures: 3                   # section III.A: 3 images per combination
  step_size: 25
  abrupt_band: 0.05
  train_abrupt_interval: 0      # the paper inserts abrupt changes only in testing
  action_cost: 0.0              # reward is eq. 5 only
  eval_iterations: 2000         # section IV: 2000 iterations
  eval_abrupt_interval: 250
  quality:
    w1: 0.3                     # eq. 4
    w2: 0.7                     # eq. 4
    threshold: 230              # eq. 2
    mu: 205.3                   # Fig. 2c
    sigma: 20.2                 # Fig. 2c
