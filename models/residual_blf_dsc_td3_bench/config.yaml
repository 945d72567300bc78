algo: td3
env:
  id: ehagym/HydraulicArm-v0
  kwargs:
    randomize: paper_bounds
    sensors: bench
    episode_length: 3.0
residual:
  base: blf_dsc
  base_config: controllers/tuned/bench/blf_dsc.yaml
  scale: 0.03
  policy_period: 0.01
  include_pressures: true
  error_scale: 0.001
  error_clip: 10.0
  residual_weight: 0.01
  rate_weight: 0.01
  tv_weight: 0.0002
policy:
  net_arch:
  - 64
  - 64
  log_std_init: -2.0
  zero_init_mean: true
  action_noise: 0.1
algo_kwargs:
  learning_rate: 0.001
  buffer_size: 200000
  batch_size: 256
  learning_starts: 1024
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  policy_delay: 2
  target_policy_noise: 0.1
  target_noise_clip: 0.3
train:
  total_timesteps: 100000
  n_envs: 16
  batched: true
  seed: 0
  train_seeds:
    range:
    - 100000
    - 1100000
  eval_seeds:
    range:
    - 50000
    - 50010
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 50000
  normalize_obs: true
  normalize_reward: false
  torch_threads: 1
  out: runs/bench/residual_blf_dsc_td3
