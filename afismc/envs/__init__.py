"""Gymnasium environments on afismc's plant (the ``gym`` extra: ``pip install afismc[gym]``).

Importing this package registers ``afismc/Tracking-v0`` (:class:`afismc.envs.tracking.TrackingEnv`)::

    import gymnasium
    env = gymnasium.make("afismc.envs:afismc/Tracking-v0", experiment="ramp", case="ISMC")

(the ``module:`` prefix imports this package first).  Importing ``afismc`` alone registers nothing.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "afismc/Tracking-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="afismc.envs.tracking:TrackingEnv")
