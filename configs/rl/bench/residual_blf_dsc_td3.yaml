# Residual TD3 on BLF-DSC (the verdict protocol's bench config) in the bench setting: 8-bit joint
# encoder and 0.5 bar pressure noise (sensors: bench) on plants drawn over the paper's bounds
# (randomize: paper_bounds).
# u = clip(u_blf_dsc + 0.03 * a, -1, 1): +-0.3 V of residual authority, decided every 10 ms.
# tv_weight 2e-4 /(V/s): 100 V/s of chatter cost as much as 0.02 mm of mean |e| (the tracking term
# is |e| / 1 mm). A policy trained with 0.01 (the PI config's weight) is the diagnostic run of
# benchmarks/residual_bench.py (DIAGNOSTICS).
algo: td3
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
  zero_init_mean: true
  action_noise: 0.1          # Gaussian exploration noise, 0.1 of the residual range
algo_kwargs:
  learning_rate: 1.0e-3
  buffer_size: 200000
  batch_size: 256
  learning_starts: 1024
  gamma: 0.98                # horizon ~50 decisions = 0.5 s
  tau: 0.005
  train_freq: 1
  gradient_steps: 4          # per vector step of 16 envs: 1 update per 4 transitions
  policy_delay: 2
  target_policy_noise: 0.1
  target_noise_clip: 0.3
train:
  total_timesteps: 100000
  n_envs: 16
  batched: true
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50010]}   # validation seeds (rl_validation of the evaluation-seed registry)
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 50000
  normalize_obs: true
  normalize_reward: false
  torch_threads: 1
  out: runs/bench/residual_blf_dsc_td3
