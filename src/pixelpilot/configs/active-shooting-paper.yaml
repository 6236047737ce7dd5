# Active shooting with the values of paper 002 (drone frontal close-up shooting), for comparison;
# slow on CPUs (200x200 frames, 2M steps). Values the paper does not give are marked.
name: active-shooting-paper
env:
  id: pixelpilot/ActiveShooting-v0
  num_envs: 1                   # the paper steps one simulator
  vectorization: native
  kwargs:
    size: 200                   # section 2.1 / Fig. 3: one 200x200 RGB frame per step
    split: train                # section 2.1: ten people (Fig. 2 a-j) for training
    max_steps: 200              # section 2.1: 20 s episodes, ~10 steps per second
    speed: 0.3                  # section 2.1: moves at 0.3 m/s ...
    down_speed: 0.15            # ... down at 0.15 m/s ...
    yaw_rate: 10.0              # ... rotations at 10 deg/s ...
    action_duration: 0.3        # ... each for 0.3 s
    r_s: 90.0                   # section 2.3, eq. 4
    r_p: 10.0
    r_n: 100.0
    d1: 0.1
    theta1: 0.1
    d2: 1.13
    theta2: 0.4
  eval_kwargs:
    split: train                # periodic evaluation: new episodes of the training people (the report
                                # evaluates both splits, section 3: "train" and "test")
network:
  name: nature                  # Table 1: conv 8x8/4 32, 4x4/2 64, 3x3/1 64, FC 512, FC 9, ReLUs
  conv_padding: [0, 1, 0]       # Table 1's sizes 200 -> 49 -> 24 -> 22 need padding 1 on the 2nd conv
  fc_size: 512                  # Table 1
agent:
  double: false                 # section 2.2 names dueling, prioritized replay and a target network only
  dueling: true                 # section 2.2: the dueling approach [22]
  prioritized: true             # section 2.2: prioritized experience replay [23]
  n_step: 1                     # not given
  gamma: 0.95                   # section 2.2
  learning_rate: 5.0e-5         # section 2.2: Adam, lambda = 0.00005
  batch_size: 32                # section 2.2: N_batch = 32
  learning_starts: 500          # not given: once the pool (500) is full
  train_freq: 1                 # not given: one update per step
  gradient_steps: 1
  target_update_interval: 500   # section 2.2: N_target = 500 steps
  loss: huber                   # eq. 1, delta_thres = 1
  huber_delta: 1.0
  exploration_initial_eps: 1.0  # section 2.2: epsilon_init = 1 ...
  exploration_final_eps: 0.1    # ... linearly to 0.1 ...
  exploration_fraction: 0.95    # ... over the first 1,900,000 of 2,000,000 steps
replay:
  capacity: 500                 # section 2.2: N_replay = 500
train:
  total_timesteps: 2000000      # section 2.2: trained for 2,000,000 steps
  seed: 0
  device: auto
  log_interval: 10000
  checkpoint_interval: 100000
eval:
  episodes: 50
  interval: 100000
task:                           # pixelpilot run active-shooting --config ... (tasks/active_shooting/config.py)
  eval_episodes: 500            # section 3: 500 random episodes per evaluation type
  eval_splits: [train, test]    # section 3 / Table 2: the ten training people and the four unseen ones
                                # (the stay baseline of Table 2 and the scripted controller always run)
