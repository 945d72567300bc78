# Residual PPO on BLF-DSC (the verdict protocol's bench config) in the bench setting: 8-bit joint
# encoder and 0.5 bar pressure noise (sensors: bench) on plants drawn over the paper's bounds
# (randomize: paper_bounds).
# u = clip(u_blf_dsc + 0.03 * a, -1, 1): +-0.3 V of residual authority, decided every 10 ms.
# tv_weight 2e-4 /(V/s): 100 V/s of chatter cost as much as 0.02 mm of mean |e| (the tracking term
# is |e| / 1 mm). A policy trained with 0.01 (the PI config's weight) is the diagnostic run of
# benchmarks/residual_bench.py (DIAGNOSTICS).
algo: ppo
env:
  id: ehagym/HydraulicArm-v0
  kwargs: {randomize: paper_bounds, sensors: bench, episode_length: 3.0}
residual:
  base: blf_dsc
  base_config: controllers/tuned/bench/blf_dsc.yaml
  scale: 0.03
  policy_period: 0.01
  include_pressures: true
  error_scale: 1.0e-3
  error_clip: 10.0
  residual_weight: 0.01
  rate_weight: 0.01
  tv_weight: 2.0e-4
policy:
  net_arch: [64, 64]
  log_std_init: -2.0
  zero_init_mean: true
algo_kwargs:
  learning_rate: 3.0e-4
  n_steps: 64                # per env: 64 x 64 = 4096 decisions per update
  batch_size: 1024
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
train:
  total_timesteps: 300000
  n_envs: 64
  batched: true
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50010]}   # validation seeds (rl_validation of the evaluation-seed registry)
  eval_freq: 20480
  eval_episodes: 10
  checkpoint_freq: 100000
  normalize_obs: true
  normalize_reward: true  # PPO is sensitive to the reward scale
  torch_threads: 1
  out: runs/bench/residual_blf_dsc_ppo
