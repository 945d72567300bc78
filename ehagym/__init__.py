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

from gymnasium.envs.registration import register as _register
from gymnasium.envs.registration import registry as _registry

__version__ = "0.1.0"

#: Registered environment ids.
ENV_IDS = ("ehagym/EHA-v0", "ehagym/HydraulicArm-v0")


def _register_envs() -> None:
    specs = {
        "ehagym/EHA-v0": ("ehagym.envs.eha_env:EHAEnv", "ehagym.envs.vector:EHAVectorEnv"),
        "ehagym/HydraulicArm-v0": (
            "ehagym.envs.arm_env:HydraulicArmEnv",
            "ehagym.envs.vector:HydraulicArmVectorEnv",
        ),
    }
    for env_id, (entry, vector_entry) in specs.items():
        if env_id in _registry:
            continue
        # 10 s at the default 1 ms control period; the envs also truncate at ``episode_length`` themselves.
        _register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, max_episode_steps=10_000)


_register_envs()
