"""bcz_lib: the library behind the BC-Z book (Jang et al., CoRL 2021, in simulation).

Each module is one concept of the paper and names the chapter that teaches it:

* :mod:`bcz_lib.modes`     -- quick / default / full run modes and their sizes (ch 0)
* :mod:`bcz_lib.artifacts` -- files under ``data/``, never downloaded (ch 0)
* :mod:`bcz_lib.tasks`     -- the 100 training and 28 held-out task sentences (ch 1)
* :mod:`bcz_lib.success`   -- success detectors, predicates on simulator state (ch 1)
* :mod:`bcz_lib.sim`       -- the MuJoCo tabletop, Panda, camera, IK controller (ch 1)
* :mod:`bcz_lib.viewer`    -- meshcat scenes, animations and static HTML (ch 1)
"""

from __future__ import annotations

__version__ = "0.1.0"

#: The tabletop's Gymnasium id: ``gymnasium.make(ENV_ID, task=..., distractors=..., robot=..., seed=...)`` after
#: ``import bcz_lib`` (or ``gymnasium.make("bcz_lib:bcz/Tabletop-v0", ...)``, which imports it). Gymnasium 1.x
#: loads no plugins from package entry points, so the registration happens on import.
ENV_ID = "bcz/Tabletop-v0"


def register_envs() -> None:
    """Register :data:`ENV_ID` with Gymnasium, its entry point :class:`bcz_lib.sim.env.BCZEnv` (ch 1); once."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        # No TimeLimit wrapper: each task ends at its own per-skill step limit (STEP_LIMITS), truncating itself.
        gymnasium.register(id=ENV_ID, entry_point="bcz_lib.sim.env:BCZEnv", max_episode_steps=None)


def make_env(task: str, **kwargs):  # noqa: ANN201 - the Gymnasium env type lives in sim.env
    """Build the simulated environment of ``task`` (ch 1). See :func:`bcz_lib.sim.env.make_env`."""
    from bcz_lib.sim.env import make_env as _make_env

    return _make_env(task, **kwargs)


register_envs()

__all__ = ["ENV_ID", "__version__", "make_env", "register_envs"]
