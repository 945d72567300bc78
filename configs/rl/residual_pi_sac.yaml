# Residual SAC on PI (k_p = 100, k_i = 15): the base with millimetres of room.
# u = clip(u_pi + 0.05 * a, -1, 1): +-0.5 V of residual authority, decided every 10 ms.
# (scale 0.1 with log_std_init -2 explored too hard: worse than PI after 10k decisions, docs/rl.md.)
algo: sac
env:
  id: ehagym/HydraulicArm-v0
  kwargs: {randomize: true, episode_length: 4.0}
residual:
  base: pi
  scale: 0.05
  policy_period: 0.01
  include_pressures: true
  error_scale: 1.0e-3
  error_clip: 10.0
  residual_weight: 0.01
  rate_weight: 0.01
policy:
  net_arch: [64, 64]
  log_std_init: -3.0
  zero_init_mean: true
algo_kwargs:
  learning_rate: 3.0e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 256       # uniform-random warm-up kept to ~1 episode (within +-scale)
  gamma: 0.98                # horizon ~50 decisions = 0.5 s
  tau: 0.005
  train_freq: 1
  gradient_steps: 2          # per vector step of 4 envs: 1 update per 2 transitions
  ent_coef: auto_0.01
train:
  total_timesteps: 30000
  n_envs: 4
  seed: 0
  train_seeds: {range: [100000, 1100000]}
  eval_seeds: {range: [50000, 50005]}
  eval_freq: 10000
  eval_episodes: 5
  checkpoint_freq: 5000
  normalize_obs: true
  normalize_reward: false
  torch_threads: 1
  out: runs/residual_pi_sac
