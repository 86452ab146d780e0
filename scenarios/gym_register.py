"""Registration of the Gymnasium environment id ``skistunt/SkiStunt-v0``.

Kept apart from :mod:`scenarios.gym_env` so that registering costs nothing: it imports only
gymnasium's registry, and the environment (MuJoCo, the plants) loads on ``gymnasium.make``.

How the id gets registered depends on the gymnasium release (``docs/gym.md``):

* gymnasium 0.26-0.29 read the ``gymnasium.envs`` entry points of installed packages on
  ``import gymnasium`` and call each one inside its namespace; ``pyproject.toml`` declares
  ``skistunt = "scenarios.gym_register:register_envs"``, so after ``pip install -e .``
  ``gymnasium.make("skistunt/SkiStunt-v0")`` works with nothing else imported;
* gymnasium 1.0 removed that plugin loader: importing :mod:`scenarios.gym_env` (or this
  module) registers the id, and ``gymnasium.make("scenarios.gym_env:skistunt/SkiStunt-v0")``
  does the import itself (gymnasium's ``module:id`` form).
"""

from __future__ import annotations

ENV_ID = "skistunt/SkiStunt-v0"
ENTRY_POINT = "scenarios.gym_env:SkiStuntEnv"


def register_envs() -> None:
    """Register ``skistunt/SkiStunt-v0`` once (idempotent: the plugin loader of gymnasium
    < 1.0 and an import of :mod:`scenarios.gym_env` may both call it)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        # no max_episode_steps: the episode length is the scenario's duration (truncation
        # inside the environment), which differs between scenario files
        register(id=ENV_ID, entry_point=ENTRY_POINT)


register_envs()
