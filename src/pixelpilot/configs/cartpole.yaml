# CartPole-v1 with rl-baselines3-zoo's tuned DQN hyperparameters (hyperparams/dqn.yml, CartPole-v1),
# so pixelpilot and Stable-Baselines3 can be compared like for like (make bench).
name: cartpole
env:
  id: CartPole-v1
  num_envs: 1
network:
  name: mlp
  hidden_sizes: [256, 256]      # zoo: net_arch=[256, 256]
agent:
  double: false                 # SB3's DQN is vanilla DQN
  learning_rate: 2.3e-3         # zoo
  batch_size: 64                # zoo
  learning_starts: 1000         # zoo
  gamma: 0.99                   # zoo
  target_update_interval: 10    # zoo, in env steps
  train_freq: 256               # zoo
  gradient_steps: 128           # zoo
  exploration_fraction: 0.16    # zoo
  exploration_initial_eps: 1.0  # SB3 default
  exploration_final_eps: 0.04   # zoo
  loss: huber                   # SB3: smooth_l1_loss
  max_grad_norm: 10.0           # SB3 default
replay:
  capacity: 100000              # zoo
train:
  total_timesteps: 50000        # zoo uses 5e4
  seed: 0
  device: cpu
  log_interval: 1000
  checkpoint_interval: 10000
eval:
  episodes: 10
  interval: 5000                # evaluate every 5k steps; checkpoints/best keeps the best weights
