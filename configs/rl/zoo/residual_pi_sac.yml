# rl_zoo3 hyperparameters: residual SAC on PI through rl_zoo3's env_wrapper hook.
#   python -m rl_zoo3.train --algo sac --env ehagym/HydraulicArm-v0 --gym-packages ehagym \
#     --conf-file configs/rl/zoo/residual_pi_sac.yml \
#     --env-kwargs randomize:True episode_length:4.0 --seed 0
ehagym/HydraulicArm-v0:
  env_wrapper:
    - agents.residual.wrapper.ResidualWrapper:
        base: pi
        scale: 0.1
        policy_period: 0.01
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_envs: 4
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  policy_kwargs: "dict(net_arch=[64, 64])"
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 256
  gamma: 0.98
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto_0.01
