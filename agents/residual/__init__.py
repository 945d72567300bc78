"""Residual RL policies on top of the analytic controllers (the only package importing torch/SB3).

* :mod:`agents.residual.wrapper` -- the Gymnasium wrapper ``u = clip(u_base + scale * a, -1, 1)``
  (numpy only);
* :mod:`agents.residual.config` -- the training config schema (numpy/yaml only);
* :mod:`agents.residual.train` -- ``ehagym train`` (SB3, torch);
* :mod:`agents.residual.controller` -- ``residual:PATH`` controllers for the evaluation harness
  (SB3 and torch imported when one is loaded);
* :mod:`agents.residual.benchmark` -- paired comparison of a residual with its base controller.

Importing this package imports neither torch nor SB3.
"""
