# CartPole-v1 with PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning").
# Values from CleanRL's pqn.py (its CartPole defaults) unless a comment says otherwise.
name: cartpole-pqn
env:
  id: CartPole-v1
  num_envs: 16                  # CleanRL: 4; more envs per rollout -> fewer, larger update rounds
  vectorization: native         # gymnasium's own batched CartPole (CartPoleVectorEnv)
network:
  name: mlp
  hidden_sizes: [120, 84]       # CleanRL pqn.py
  layer_norm: true              # CleanRL pqn.py: LayerNorm after each hidden layer (PQN's key ingredient)
agent:
  algo: pqn
  learning_rate: 1.0e-3         # CleanRL: 2.5e-4 with RAdam (Adam here); 1e-3 solved 2-3x sooner (2 seeds)
  anneal_lr: true               # CleanRL
  gamma: 0.99                   # CleanRL
  q_lambda: 0.65                # CleanRL
  num_steps: 32                 # CleanRL: 128 (with 4 envs: 512 transitions a rollout; here 16 x 32)
  num_minibatches: 4            # CleanRL
  update_epochs: 4              # CleanRL
  loss: mse                     # CleanRL: F.mse_loss
  max_grad_norm: 10.0           # CleanRL
  exploration_initial_eps: 1.0  # CleanRL start_e
  exploration_final_eps: 0.05   # CleanRL end_e
  exploration_fraction: 0.2     # CleanRL: 0.5 of 500k steps; 0.2 of 100k here
train:
  total_timesteps: 100000       # CleanRL: 500k
  seed: 0
  device: cpu
  log_interval: 5000
  checkpoint_interval: 50000
eval:
  episodes: 10
  interval: 5000
