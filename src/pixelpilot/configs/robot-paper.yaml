# Detector-guided mobile robot with the values of paper 003 (section 2.2: 8 cameras at 320 x 160 YUV;
# section 3: Double DQN, Adam lr 1e-5, eps 1e-4, batch 32, MSE loss). For comparison: the budgets
# below do not fit 2 CPU cores in a session (the CPU default is configs/robot.yaml). Values the paper
# does not give are as in robot.yaml.
name: robot-paper
env:
  id: pixelpilot/Robot-v0
  num_envs: 1
  vectorization: sync
  kwargs:
    cameras: 8                  # paper: 8 vision sensors
    camera_width: 320           # paper: 320 x 160
    camera_height: 160
    front_cameras: 2            # what the DQN and the in-loop detector see (the two facing forward)
    obs_width: 160              # per front camera (not in the paper)
    obs_height: 80
    detection_channel: true     # the detection heat map channel (env: boxes from segmentation)
    frames_per_step: 2          # a decision every 0.1 s (not in the paper)
    max_frames: 240             # 12 s episodes
    stop_rule: auto             # paper: "stop" occurs when the robot ahead brakes hard or one cuts in
    traffic_look: robot         # the other robots drawn as mobile robots (deck, wheels, mast, sensor head, their own
                                # hues); "car": the road world's cars, which look like the parked cars (obstacles)
    lane_change_check: true     # not in the paper: left/right is made only where MOBIL's safety criterion holds
                                # (no robot alongside; the new follower and the robot brake <= 3 m/s^2); without
                                # it 7 of 8 crashes were changes into a robot passing alongside (BENCHMARKS.md)
    scenario_seeds: null        # the task gives the training pool (task.train_seed_offset)
    # reward (the paper gives none): progress + speed band - collision - hard braking - lane changes
    progress_reward: 1.0        # per step at 80 km/h (distance / the distance at 80 km/h)
    band_reward: 0.1            # speed within 30-80 km/h
    collision_penalty: 10.0     # and the episode terminates
    hard_brake_penalty: 0.1     # a step braking harder than 4 m/s^2
    lane_change_penalty: 0.05   # a step whose left/right changed the target lane
  eval_kwargs: {}
network:
  name: conv                    # paper: three 2-D conv layers, ReLU, dropout after the convolutions
  layers: [[32, 5, 2], [64, 3, 2], [64, 3, 2]]
  fc_size: 256                  # not given in the paper
agent:
  double: true                  # paper: Double DQN
  dueling: false
  gamma: 0.95                   # not given in the paper; 2 s horizon at 10 decisions/s
  learning_rate: 1.0e-5         # paper: 1e-5
  adam_eps: 1.0e-4              # paper: epsilon 0.0001
  batch_size: 32                # paper: 32
  loss: mse                     # paper: mean squared error
  learning_starts: 10000
  n_step: 1                     # paper: one-step Double DQN targets
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 10000
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.2
replay:
  capacity: 100000              # 100k x 4 x 80 x 320 uint8 = 10 GB
train:
  total_timesteps: 500000       # not given in the paper
  seed: 0
  device: cpu
  torch_threads: 1
  save_replay: never
  log_interval: 500
  checkpoint_interval: 2000
eval:
  episodes: 1                   # periodic evaluation is off (interval 0); the task evaluates by CV
  interval: 0
task:
  scenario_seeds: 300           # CV pool: scenario seeds 0..299 in 5 disjoint folds
  folds: 5
  train_seed_offset: 100000     # the DQN trains on scenario seeds 100000.. (none in any fold)
  train_seeds: 200
  steps_per_seed: 40            # data set: env steps rendered per scenario seed ...
  every: 8                      # ... all 8 cameras every 8th step
  eval_episodes_per_fold: 20     # closed-loop episodes per fold (cut-in / hard-braking seeds first)
  loop_detector: faster_rcnn    # the heat map the DQN plays with in evaluation: faster_rcnn or segmentation
  train_heatmap: faster_rcnn    # ... and trains with (fold 1's detector in the training loop)
  detector_workers: 2           # fold detectors two at a time, one process each (a GPU machine: 1, threads as it has)
  min_object_height: 12         # px: KITTI's 25 of 375 px scaled to the 160 px frame; every object scored beside
  detector:
    arch: small                 # paper: Faster R-CNN, backbone not given. The rig's objects are 8-120 px here;
                                # mobilenet_v3_large_320_fpn (anchors from 32 px) is the other torchvision choice
    min_size: 160               # the camera's height: torchvision does not upsample the frames
    max_size: 320
    iterations: 20000           # not given in the paper
    batch_size: 8
    lr: 0.02
    schedule: cosine
    threshold: 0.5
    repeat_threshold: 1.0       # repeat-factor sampling (LVIS), not in the paper: people are in few frames
    threads: 1                  # 2 OpenMP threads on 2 cores shared with other jobs ran 4-6x slower
