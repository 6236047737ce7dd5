# Active shooting (paper 002): a DQN flies a drone to a frontal close-up of a person in a city block,
# from the camera's pixels, and is evaluated on the four people it never saw (split by person).
# The CPU default: 84x84 frames (render ~3 ms/frame, benchmarks/bench_drone.py), a larger replay
# pool and scaled rewards; the paper's values are in active-shooting-paper.yaml. Values not tuned
# yet are marked.
name: active-shooting
env:
  id: pixelpilot/ActiveShooting-v0
  num_envs: 4
  vectorization: native         # one model and one renderer for all envs, frames equal the single env's
  kwargs:
    size: 84                    # paper 200; 84 keeps the head ~13 px tall at the shot (fovy 45)
    split: train                # paper Fig. 2 a-j
    max_steps: 200              # paper section 2.1: 20 s at ~10 steps per second
    # actions, eq. 4 rewards and bounds: the env's defaults are the paper's (section 2.1, 2.3)
  eval_kwargs:
    split: train                # periodic evaluation and the best checkpoint on training people only;
                                # the unseen (test) people are for the final report
network:
  name: nature                  # paper Table 1 at 84x84 (84 -> 20 -> 9 -> 7)
  fc_size: 512
agent:
  double: true                  # not in the paper
  dueling: true                 # paper section 2.2
  prioritized: true             # paper section 2.2
  n_step: 1
  gamma: 0.95                   # paper section 2.2
  reward_scale: 0.01            # targets in units of 100 reward: the held shot earns ~101 per step, so
                                # Q reaches ~2000 (1 / (1 - 0.95) x 101); not in the paper
  learning_rate: 1.0e-4         # paper 5e-5; not tuned
  batch_size: 32                # paper section 2.2
  learning_starts: 2000
  train_freq: 1                 # one update per vector step = every 4 env steps
  gradient_steps: 1
  target_update_interval: 2000  # paper 500 (with a 500-frame pool); not tuned
  loss: huber                   # paper eq. 1
  huber_delta: 1.0
  exploration_initial_eps: 1.0  # paper section 2.2
  exploration_final_eps: 0.1    # paper section 2.2
  exploration_fraction: 0.5     # paper 0.95 of 2M steps; not tuned
replay:
  capacity: 20000               # paper 500; 20k 84x84 RGB frames = 0.42 GiB
train:
  total_timesteps: 300000       # not tuned: ~1500 episodes
  seed: 0
  device: cpu
  torch_threads: 1
  save_replay: never
  log_interval: 2000
  checkpoint_interval: 50000
eval:
  episodes: 40
  interval: 25000
task:
  eval_episodes: 200            # paper section 3: 500
  eval_splits: [train, test]    # paper Table 2
  baseline: stay                # paper Table 2's baseline
