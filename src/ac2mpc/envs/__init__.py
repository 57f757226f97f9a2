"""Gymnasium environments, registered on import of ``ac2mpc``.

* ``ac2mpc/SpeedTracking-v0``: the AC2MPC compensator's environment (MPC inside, 32 obs).
* ``ac2mpc/SpeedTrackingAC-v0``: the standalone agent's environment (12 obs).

Both take the keyword arguments of :class:`~ac2mpc.envs.speed_tracking.SpeedTrackingEnv`.
"""

from gymnasium.envs.registration import register, registry

ENV_IDS = {"ac2mpc": "ac2mpc/SpeedTracking-v0", "ac": "ac2mpc/SpeedTrackingAC-v0"}

for _agent, _id in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="ac2mpc.envs.speed_tracking:SpeedTrackingEnv",
                 kwargs={"agent": _agent}, disable_env_checker=False)
