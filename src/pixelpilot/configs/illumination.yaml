# Illumination (paper 000), default: reaches the issue 3 goals on 2 CPU cores in minutes.
# The paper's own values are in illumination-paper.yaml; departures from them are noted here.
name: illumination
env:
  id: pixelpilot/Illumination-v0
  num_envs: 4                   # batched natively (identical frames to SyncVectorEnv)
  vectorization: native
  kwargs:
    episode_length: 500      # paper Procedure 1: 500 steps per episode
    terminate_on_invalid: false # paper ends an episode on an inapplicable transition; clipping teaches more per step
network:
  name: strided                 # paper Table 2: 4 conv 16/32/64/128 + FC 128 (the paper config names it illumination)
  fc_size: 128
agent:
  double: true
  gamma: 0.95                   # paper 0.99; 0.95 (horizon ~20 steps, longer than the ~12-step recovery) learns faster
  learning_rate: 5.0e-4         # not given in the paper
  batch_size: 32
  learning_starts: 2000
  train_freq: 1                 # one update per vector step = every 4 env steps
  gradient_steps: 1
  target_update_interval: 2000  # env steps (paper: every 10 episodes = 5000 steps)
  loss: huber                   # paper Procedure 1
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.02
  exploration_fraction: 0.2
replay:
  capacity: 50000               # paper 1000; 50k 32x32 frames = 150 MB
train:
  total_timesteps: 80000        # paper: 1000 episodes x 500 steps = 500k
  seed: 0
  device: cpu
  torch_threads: 1              # 2 threads are no faster for this small net and stall when the CPUs are shared
  save_replay: never            # a checkpoint without the replay is written in a fraction of a second
  log_interval: 2000
  checkpoint_interval: 20000
eval:
  # Not in the paper (it uses the last network). The task evaluates the best periodic checkpoint
  # (task.checkpoint: best): every 5k env steps, 6 episodes played on the training vehicles'
  # *training* images in the protocol's shape (2000 steps, an abrupt change every 250), scored by the
  # training reward (in the strict zone, minus the action cost: slow recovery and oscillation both
  # cost). The last checkpoint is a coin toss here: on this 2-core AMD EPYC host seed 0's gave
  # in-zone 0.845 on the test images (docs/experiments/illumination.md).
  episodes: 6
  num_envs: 6                   # the 6 episodes in lockstep: one forward pass a step
  interval: 5000
  best_metric: mean_return
task:
  train_vehicles: [white_sedan, red_hatchback, black_suv]
  unseen_vehicles: [silver_sedan, blue_suv, yellow_compact]
  # manifests: [/path/to/rig/manifest.csv]   # your own captures (vehicle,lamp1,lamp2,capture,path): nothing is
  #                                          # rendered; name its vehicles in train_vehicles/unseen_vehicles
  cache_dir: null               # rendered datasets; null: $PIXELPILOT_CACHE/illumination or ~/.cache/pixelpilot/illumination
  resolution: 32                # paper 224; 32x32 holds the brightness cues and trains ~3x faster than 64x64
  captures: 3                   # paper section III.A
  step_size: 25                 # settings per action: from the darkest settings to the zone in ~12 steps
  abrupt_band: 0.05             # abrupt jumps land in the top/bottom 5 % of settings
  train_abrupt_interval: 100
  action_cost: 0.05             # not in the paper: breaks the tie between staying and stepping inside the zone
  train_zone_fraction: 0.15     # not in the paper: training rewards a stricter zone (15 % of training images),
                                # so the agent settles inside the evaluated 20 % zone, not on its noisy edge
  eval_iterations: 2000         # paper section IV
  eval_abrupt_interval: 250
  quality:
    w1: 0.3                     # paper eq. 4
    w2: 0.7                     # paper eq. 4
    threshold: 230              # paper eq. 2 (L* on 0-255)
    mu: 205.3                   # paper Fig. 2c
    sigma: 20.2                 # paper Fig. 2c
    weight_norm: peak           # Gaussian scaled to peak 1 (the raw pdf makes L_w ~50x smaller than E)
    entropy_scale: 8.0          # E / log2(256): both terms in [0, 1]
    combined_level: mean        # mean of the two lamps' DALI levels
    zone_fraction: 0.2          # c: every training vehicle has >= 20 % of its training images in the zone
