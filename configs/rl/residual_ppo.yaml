# Residual PPO on BLF-DSC: on-policy, state-independent log_std starting at -2 (std 0.14 * scale),
# mean head zeroed; rewards normalized by VecNormalize (PPO is sensitive to their scale).
algo: ppo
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
  log_std_init: -2.0
  zero_init_mean: true
algo_kwargs:
  learning_rate: 3.0e-4
  n_steps: 512              # per env: 4 x 512 = 2048 decisions per update
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
train:
  total_timesteps: 100000
  n_envs: 4
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50005]}
  eval_freq: 8192
  eval_episodes: 5
  checkpoint_freq: 20000
  normalize_obs: true
  normalize_reward: true
  torch_threads: 1
  out: runs/residual_blf_dsc_ppo
