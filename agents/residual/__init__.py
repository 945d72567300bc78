"""Residual RL policies on top of the analytic controllers (the only package importing torch/SB3).

* :mod:`agents.residual.core` -- the residual mechanics ``u = clip(u_base + scale * a, -1, 1)``
  over ``N`` envs: base controller, held residual, features, the reward (numpy only);
* :mod:`agents.residual.wrapper` -- the Gymnasium wrapper of one env (the core with one row), the
  residual settings and the seed schedule (numpy only);
* :mod:`agents.residual.config` -- the training config schema (numpy/yaml only);
* :mod:`agents.residual.vec` -- :class:`~agents.residual.vec.ResidualVecEnv` and
  :func:`~agents.residual.vec.make_vec_env`, residual envs as an SB3 ``VecEnv`` on the batched
  physics (imports SB3);
* :mod:`agents.residual.train` -- ``ehagym train`` (SB3, torch);
* :mod:`agents.residual.controller` -- ``residual:PATH`` controllers for the evaluation harness
  (SB3 and torch imported when one is loaded);
* :mod:`agents.residual.benchmark` -- paired comparison of a residual with its base controller.

Importing this package imports neither torch nor SB3.
"""
