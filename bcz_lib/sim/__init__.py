"""The simulated world of BC-Z (chapter 1; paper §4, App. B).

One concept per module:

* :mod:`bcz_lib.sim.objects`    -- the two object sets and their primitive geometry
* :mod:`bcz_lib.sim.variation`  -- the 12 "robots" (camera, colours, lighting) and seeded poses
* :mod:`bcz_lib.sim.scene`      -- the MuJoCo model (Panda, table, camera, objects) and ``world_state``
* :mod:`bcz_lib.sim.controller` -- damped-least-squares differential IK: actions to joint targets
* :mod:`bcz_lib.sim.render`     -- fast offscreen rendering of the head camera
* :mod:`bcz_lib.sim.env`        -- the Gymnasium environment, ``make_env``
* :mod:`bcz_lib.sim.motion`     -- a tiny scripted-motion helper (``move_to``, ``pick_up``)
* :mod:`bcz_lib.sim.state`      -- ``world_state``: a scene's :class:`~bcz_lib.world_state.WorldState`

Modules are imported lazily by their users; importing this package is cheap.
What the tasks and their success detectors read of the world, the object
names (:mod:`bcz_lib.object_sets`) and the state snapshot
(:mod:`bcz_lib.world_state`), lives below this package: only the environment
reads the tasks and detectors, and nothing they import is in here.
"""
