"""Residual RL policies on top of the analytic controllers (the only package importing torch/SB3).

* :mod:`agents.residual.wrapper` -- the Gymnasium wrapper ``u = clip(u_base + scale * a, -1, 1)``
  (numpy only);
* :mod:`agents.residual.config` -- the training config schema (numpy/yaml only);
* :mod:`agents.residual.vec` -- :func:`make_vec_env`, residual envs as an SB3 ``VecEnv`` on the
  batched physics (SB3 imported when one is built);
* :mod:`agents.residual.train` -- ``ehagym train`` (SB3, torch);
* :mod:`agents.residual.controller` -- ``residual:PATH`` controllers for the evaluation harness
  (SB3 and torch imported when one is loaded);
* :mod:`agents.residual.benchmark` -- paired comparison of a residual with its base controller.

Importing this package imports neither torch nor SB3.
"""

from agents.residual.vec import make_vec_env

__all__ = ["make_vec_env"]
