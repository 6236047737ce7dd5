# Detector-guided mobile robot (paper 003): a Double DQN drives a robot among other robots and
# pedestrians on a multi-lane road (pixelpilot/Robot-v0) from its two front cameras (YUV,
# downscaled) and a detection heat map; a torchvision Faster R-CNN trained from scratch on rendered
# frames is the detector. CPU default for 2 shared cores: the paper's structure at a quarter of its
# camera pixels and a short run; configs/robot-paper.yaml has the paper's values. Values the paper
# does not give are marked.
name: robot
env:
  id: pixelpilot/Robot-v0
  num_envs: 1
  vectorization: sync
  kwargs:
    cameras: 8                  # paper: 8 vision sensors
    camera_width: 160           # paper: 320 x 160; half of each side renders and detects faster on CPUs
    camera_height: 80
    front_cameras: 2            # what the DQN and the in-loop detector see (the two facing forward)
    obs_width: 80               # per front camera (not in the paper)
    obs_height: 40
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
  learning_rate: 1.0e-4         # paper: 1e-5; 10x for a short CPU run
  adam_eps: 1.0e-4              # paper: epsilon 0.0001
  batch_size: 32                # paper: 32
  loss: mse                     # paper: mean squared error
  learning_starts: 500
  n_step: 3                     # not in the paper: carries the crash penalty back faster in a short run
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 1000
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  exploration_fraction: 0.5
replay:
  capacity: 20000
train:
  total_timesteps: 4000         # ~35 episodes: a CPU budget, far short of convergence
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
  scenario_seeds: 100           # CV pool: scenario seeds 0..99 split into 5 disjoint folds (~4,000 frames)
  folds: 5
  train_seed_offset: 100000     # the DQN trains on scenario seeds 100000.. (none in any fold)
  train_seeds: 200
  steps_per_seed: 40            # data set: env steps rendered per scenario seed ...
  every: 8                      # ... all 8 cameras every 8th step
  eval_episodes_per_fold: 10    # closed-loop episodes per fold (cut-in / hard-braking seeds first): 50 hazard
                                # episodes, so one collision is 2 % of the <= 5 % goal
  loop_detector: faster_rcnn    # the heat map the DQN plays with in evaluation: faster_rcnn or segmentation
  train_heatmap: faster_rcnn    # ... and trains with: fold 1's detector in the training loop (or segmentation)
  detector_workers: 2           # fold detectors trained two at a time, one process and one thread each (2 cores)
  min_object_height: 6          # px: smaller objects are don't-care in the scores (KITTI's 25 of 375 px,
                                # scaled to the 80 px frame); the scores of every object are reported beside
  detector:
    arch: small                 # torchvision FasterRCNN on a stride-4 backbone with anchors of 6-48 px: the
                                # rig's objects are 4-60 px (half under 8 px tall); mobilenet_v3_large_320_fpn's
                                # 32 px smallest anchor found none of them (recall 0 after 80 iterations)
    min_size: 80                # the camera's height: torchvision does not upsample the frames
    max_size: 160
    iterations: 2000            # ~0.3 s each on a quiet core (batch 8): ~10 min per fold, two folds at a time
                                # (held-out fold 1: recall 0.852 -> 0.933, person AP 0.43 -> 0.87 from 1,000 to
                                # 2,000; BENCHMARKS.md "Robot detector")
    batch_size: 8
    lr: 0.02
    schedule: cosine
    threshold: 0.5
    repeat_threshold: 1.0       # repeat-factor sampling (LVIS): frames with people (8 % of them) drawn 3.5x as
                                # often; held-out fold: recall 0.737 -> 0.790, people found 0 % -> 53 % (BENCHMARKS.md)
    threads: 1                  # 2 OpenMP threads on 2 cores shared with other jobs ran 4-6x slower
