# Illumination (paper 000) with PQN (agent.algo: pqn; Gallici et al. 2024, "Simplifying Deep Temporal
# Difference Learning", and CleanRL's pqn.py, or "purejaxql Atari": the paper's own code's
# config/alg/pqn_atari.yaml, for the values it cites): the
# studio, the reward and the task are configs/illumination.yaml's; the learner is PQN: many natively
# batched envs, Q(lambda) returns over short rollouts, epochs of minibatches, LayerNorm in the network,
# no replay buffer and no target network. Values not from the paper or CleanRL are measured here.
# Measured (one seed, BENCHMARKS.md): test in-zone 0.9695 (the oracle's), unseen 0.976, recovery ratio 1.0.
name: illumination-pqn
env:
  id: pixelpilot/Illumination-v0
  num_envs: 32                  # PQN learns from many parallel envs (purejaxql Atari: 128); natively batched
  vectorization: native
  kwargs:
    episode_length: 500      # paper Procedure 1: 500 steps per episode
    terminate_on_invalid: false # paper ends an episode on an inapplicable transition; clipping teaches more per step
network:
  name: strided                 # paper Table 2: 4 conv 16/32/64/128 + FC 128 (the paper config names it illumination)
  fc_size: 128
  layer_norm: true              # PQN: LayerNorm after every hidden layer instead of a target network
agent:
  algo: pqn
  gamma: 0.95                   # as configs/illumination.yaml (horizon ~20 steps)
  q_lambda: 0.65                # CleanRL
  num_steps: 16                 # purejaxql Atari: 32 steps x 128 envs; 16 x 32 here (512 transitions per rollout)
  num_minibatches: 8            # 8 of 64 transitions
  update_epochs: 2              # purejaxql Atari: 2
  learning_rate: 5.0e-4         # as configs/illumination.yaml (purejaxql Atari: 2.5e-4 RAdam)
  anneal_lr: true               # CleanRL
  loss: huber                   # paper Procedure 1 (CleanRL: mse)
  max_grad_norm: 10.0           # CleanRL
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.02
  exploration_fraction: 0.2     # as configs/illumination.yaml
train:
  total_timesteps: 200000       # paper: 1000 episodes x 500 steps = 500k; PQN trades samples for speed
  seed: 0
  device: cpu
  torch_threads: 1              # 2 threads are no faster for this small net and stall when the CPUs are shared
  save_replay: never            # a checkpoint without the replay is written in a fraction of a second
  log_interval: 2000
  checkpoint_interval: 20000
eval:
  episodes: 5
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
