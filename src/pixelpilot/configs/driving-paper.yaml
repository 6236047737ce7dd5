# Driving with the values of paper 004 (Aikins, Jagtap and Gao: a DQN drives in CARLA from a semantic
# camera and a LiDAR), in the MuJoCo road world (pixelpilot/Driving-v0). For comparison; it does not
# fit this repository's reference machine (2 CPU cores, 24 GiB): see the comments. The CPU default is
# configs/driving.yaml.
name: driving-paper
env:
  id: pixelpilot/Driving-v0
  num_envs: 1                   # the paper drives one car in one CARLA server
  vectorization: sync
  kwargs:
    size: 150                   # section II.A.a: state 12 x 150 x 150 (3 LiDAR BEV + 3 semantic RGB frames)
    flat: false                 # the paper concatenates one 12-channel state but feeds each sensor its own
                                # CNN (section II.A.d): the dict keeps the towers apart (flat: true gives the 12 channels)
    camera: semantic            # section II.A.a: semantic RGB front view
    frames_per_step: 3          # section II.A.e: three simulation steps per env step
    fps: 20.0                   # section II.A.e: 20 FPS
    max_frames: 500             # section II.A.e: times out at 500 simulation steps
    lidar_channels: 16          # not given (CARLA's default LiDAR has 32 channels)
    lidar_azimuth: 360          # not given; 1 degree (CARLA's LiDAR turns at 10 Hz with ~56k points/s)
    collision_weight: 200.0     # section II.A.c: -200 r_col
    radar_distance: 3.0         # section II.A.c: r_radar = -1 within 3 m
    cont_reward: 0.1            # r_cont: not given
    num_roads: 16               # not in the paper (CARLA towns): a pool of 16 generated roads, scenes cached
  eval_kwargs:
    road_seed_offset: 100000    # evaluation on roads never trained on
network:
  name: two_branch              # section II.A.d: one CNN per sensor (LiDAR, semantic image), outputs concatenated
  filters: [64, 64, 64]         # section II.A.d: three conv layers of 64 filters, kernels 8, 4, 3 (strides 4, 2, 1: not given)
  fc_size: 512                  # not given
agent:
  double: false                 # section I.B.2 / Algorithm 1: plain deep Q-learning with a target network
  dueling: false
  gamma: 0.99                   # not given
  learning_rate: 1.0e-4         # not given
  batch_size: 128               # section II.A.e
  learning_starts: 1000         # not given
  train_freq: 1                 # Algorithm 1: a training step per env step ("if time to train")
  target_update_interval: 3000  # section II.A.e: online and target networks synced every 3000 env steps
  loss: huber                   # eq. 4: smooth L1 with alpha = 1
  huber_delta: 1.0
  exploration_initial_eps: 1.0  # epsilon-greedy (section II.A.e); the schedule is not given
  exploration_final_eps: 0.05
  exploration_fraction: 0.1
replay:
  capacity: 100000              # section II.A.e: replay memory of 100,000. At 12 x 150 x 150 uint8 = 270 kB per
                                # state this is ~27 GB even with each frame stored once: more than 24 GiB, so the
                                # replay's memory check refuses it here (try --set replay.capacity=50000)
train:
  total_timesteps: 16700000     # section II.A.e: 100,000 episodes x 167 env steps. At ~30 env steps/s for the env
                                # alone on 2 cores (benchmarks/bench_driving.py) that is ~6 days before any update
  seed: 0
  device: auto                  # the paper trains on an RTX 3060; a batch-128 update of two 150 px towers is slow on CPUs
  log_interval: 5000
  checkpoint_interval: 100000
eval:
  episodes: 10
  interval: 100000
