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


def make_env(task: str, **kwargs):  # noqa: ANN201 - the Gymnasium env type lives in sim.env
    """Build the simulated environment of ``task`` (ch 1). See :func:`bcz_lib.sim.env.make_env`."""
    from bcz_lib.sim.env import make_env as _make_env

    return _make_env(task, **kwargs)


__all__ = ["__version__", "make_env"]
