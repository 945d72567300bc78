# Residual SAC on PI (the verdict protocol's bench config) in the bench setting: 8-bit joint encoder
# and 0.5 bar pressure noise (sensors: bench) on plants drawn over the paper's bounds
# (randomize: paper_bounds).
# u = clip(u_pi + 0.05 * a, -1, 1): +-0.5 V of residual authority, decided every 10 ms.
# tv_weight 0.01 /(V/s): 10 V/s of added chatter cost as much as 0.1 mm of mean |e| (the tracking
# term is |e| / 1 mm).
algo: sac
env:
  id: ehagym/HydraulicArm-v0
  kwargs: {randomize: paper_bounds, sensors: bench, episode_length: 3.0}
residual:
  base: pi
  base_config: controllers/tuned/bench/pi.yaml
  scale: 0.05
  policy_period: 0.01
  include_pressures: true
  error_scale: 1.0e-3
  error_clip: 10.0
  residual_weight: 0.01
  rate_weight: 0.01
  tv_weight: 0.01
policy:
  net_arch: [64, 64]
  log_std_init: -3.0
  zero_init_mean: true
algo_kwargs:
  learning_rate: 3.0e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 1024
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  ent_coef: auto_0.01
train:
  total_timesteps: 300000
  n_envs: 16
  batched: true
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50010]}
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 100000
  normalize_obs: true
  normalize_reward: false
  torch_threads: 1
  out: runs/bench/residual_pi_sac_300k
