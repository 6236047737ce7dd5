# Driving (paper 004, Aikins et al.): a DQN drives a car through a MuJoCo town from a semantic camera
# and a LiDAR bird's-eye image (pixelpilot/Driving-v0), with the paper's actions, reward terms, frame
# stacking and episode ends. CPU default for 2 cores / 24 GiB: the same structure as
# configs/driving-paper.yaml at 64 x 64 px, a smaller replay and a shorter run. Values the paper does
# not give, and departures from it, are noted.
name: driving
env:
  id: pixelpilot/Driving-v0
  num_envs: 1
  vectorization: sync
  kwargs:
    size: 64                    # paper: 150. 64 px renders ~2x faster per frame and the towers update
                                # much faster on CPUs (benchmarks/bench_driving.py)
    flat: false                 # one tower per sensor key, as the paper's two CNNs
    camera: semantic
    frames_per_step: 3          # paper: 3 simulation frames per env step
    fps: 20.0                   # paper: 20 Hz
    max_frames: 500             # paper: 500 simulation frames (167 env steps)
    lidar_channels: 16
    lidar_azimuth: 180          # 2 degrees: about one 0.8 m pixel at the BEV's edge (paper config: 360 for 150 px)
    collision_weight: 200.0     # paper: -200 r_col
    radar_distance: 3.0         # paper: 3 m
    cont_reward: 0.1            # not given in the paper
    num_roads: 16               # 16 training roads (their scenes stay compiled; a new road costs ~60 ms)
    aeb: true                   # not in the paper (its agent has none): training drives the car with its own
                                # emergency braking as a shield (Driving-v0's docstring; the shield: section)
    aeb_penalty: -1.0           # not in the paper: the cost of a frame the AEB brakes in, added to the learner's
                                # reward only (never an evaluation's): as much as the best frame earns (r_speed's
                                # peak +1, r_cont 0.1), so an override never pays
  eval_kwargs:
    road_seed_offset: 100000    # evaluation on roads never trained on
    aeb: false                  # the periodic evaluation (which picks the best checkpoint) drives without the
                                # AEB: the policy is judged alone (issue 43). The task reports the pick twice:
                                # "dqn" without the AEB, "dqn_aeb" with it (task.aeb); the attacks run without it
    teacher: false              # evaluations never let the lane keeper brake for the agent (a training setting)
network:
  name: two_branch              # paper: one CNN per sensor, kernels 8, 4, 3
  filters: [32, 64, 64]         # paper: 64, 64, 64; the first layer at 32 halves its cost at 64 px
  fc_size: 512                  # not given in the paper
agent:
  double: true                  # not in the paper (plain DQN): Double DQN is the stabler default
  dueling: false
  gamma: 0.99                   # not given in the paper
  learning_rate: 2.5e-4         # not given in the paper; Mnih et al. 2015's value, for short CPU runs
  batch_size: 32                # paper: 128; 32 (Mnih et al.) keeps updates affordable on 2 shared CPU cores
  learning_starts: 2000
  n_step: 3                     # not in the paper: 3-step returns carry the crash penalty back faster in a short run
  train_freq: 4                 # paper: every env step; every 4th keeps updates from dominating on CPUs
  gradient_steps: 1
  target_update_interval: 2000  # paper: every 3000 env steps; 2000 gives a 30k-step run 15 syncs
  loss: huber                   # paper eq. 4: smooth L1, alpha 1
  huber_delta: 1.0
  reward_scale: 0.1             # not in the paper: the -200 crash and the ~+3/step shaping in Huber's quadratic range
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.3     # 9k steps of annealing in the 30k-step run
  demo_loss_weight: 1.0         # not in the paper: DQfD's large-margin loss (Hester et al. 2018; lambda 1, margin
  demo_margin: 0.8              # 0.8) on the lane keeper's transitions and the AEB's overrides. Measured (30k steps, 100 held-out
                                # episodes, seeds 0-2): collisions 0.27 / 0.07 / 0.16, route 0.93 / 0.87 / 0.88
shield:                         # not in the paper: learning from the AEB's overrides (issue 43; ShieldConfig)
  store: executed               # an overridden step is stored with the brake the car executed, true to the
                                # dynamics that made the next state (DQfD, Hester et al. 2018; learning from
                                # interventions): the learner models the car without its AEB
  margin: true                  # and counts as a demonstration for the margin loss above (lambda 1, margin 0.8):
                                # Q(brake) above the agent's chosen action where the AEB had to step in
guide:                          # not in the paper: exploration guided by the world's lane keeper (README,
  policy: lane_keeper           # "Guided exploration"): half the steps at first, none from 15k on. Measured
  initial_fraction: 0.5         # (30k steps, one seed, 20 held-out episodes): route completion 0.52 -> 0.91,
  final_fraction: 0.0           # collisions 0.25 -> 0.15 (BENCHMARKS.md). Remove the section for the
  fraction_steps: 15000         # paper's unguided learner (configs/driving-paper.yaml has none)
replay:
  capacity: 50000               # paper: 100,000; 50k states of 12 x 64 x 64 uint8 (49 kB) are ~2.5 GB
train:
  total_timesteps: 30000        # paper: 100,000 episodes (16.7M steps); ~250 episodes here, ~45 min on 2
                                # shared cores with updates (one session's budget, issue 13); more goes further
  seed: 0
  device: cpu
  torch_threads: 1
  save_replay: never
  log_interval: 1000
  checkpoint_interval: 10000
eval:
  episodes: 5                   # periodic, on held-out roads (eval_kwargs); picks checkpoints/best. The task
                                # reports on another held-out set (task.eval_road_seed_offset)
  interval: 10000
  confirm_episodes: 50          # not in the paper: the best (on 5 episodes) kept only where it beats the last
                                # checkpoint on 50 fresh roads (tasks/pick.py). One run with a more cautious
                                # training AEB picked 10k (return 169 on 5) over 30k (143): on the task's 100
                                # held-out roads 66 against 152, collisions 0.31 against 0.23 (experiments)
