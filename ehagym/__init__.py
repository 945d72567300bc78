"""ehagym: Gymnasium environments and a controller-evaluation harness for electrohydraulic actuators.

Importing the package registers the environments (``gymnasium.make`` them by id):

* ``ehagym/EHA-v0``: one single-rod EHA driving the paper's mass-spring load
  (:class:`ehagym.envs.eha_env.EHAEnv`);
* ``ehagym/HydraulicArm-v0``: the two-link arm driven by two EHAs
  (:class:`ehagym.envs.arm_env.HydraulicArmEnv`).

Both have a batched ``vector_entry_point`` (``gymnasium.make_vec(..., vectorization_mode=
"vector_entry_point")``) and take their variants through ``kwargs`` (``randomize``,
``reference``, ``sensors``, ``control_period``, ``episode_length``, ...) or a scenario spec
(``spec=``, :mod:`ehagym.spec`).
"""

from ehagym.envs.registration import ENV_IDS, register_envs

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "__version__"]

register_envs()
