# Residual TD3 on BLF-DSC: deterministic actor (last layer zero: starts at the base controller),
# Gaussian exploration noise of 0.1 * scale.
algo: td3
env:
  id: ehagym/HydraulicArm-v0
  kwargs: {randomize: true, episode_length: 4.0}
residual:
  base: blf_dsc
  scale: 0.02
  policy_period: 0.01
  include_pressures: true
  error_scale: 1.0e-3
  error_clip: 10.0
  residual_weight: 0.01
  rate_weight: 0.01
policy:
  net_arch: [64, 64]
  zero_init_mean: true
  action_noise: 0.1
algo_kwargs:
  learning_rate: 1.0e-3
  buffer_size: 200000
  batch_size: 256
  learning_starts: 256
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 2
  policy_delay: 2
  target_policy_noise: 0.1
  target_noise_clip: 0.3
train:
  total_timesteps: 40000
  n_envs: 4
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50005]}
  eval_freq: 8000
  eval_episodes: 5
  checkpoint_freq: 10000
  normalize_obs: true
  normalize_reward: false
  torch_threads: 1
  out: runs/residual_blf_dsc_td3
