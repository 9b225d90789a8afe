"""cassie-mjx: hierarchical RL for the Cassie biped in MuJoCo MJX.

Layout (one concept, one place):

* ``cassie_mjx.model.build_cassie`` -- the robot (generates assets/cassie.xml)
* ``cassie_mjx.scene``              -- floor, ball, contact pairs, solver options
* ``cassie_mjx.robot``              -- state layout and sensor functions
* ``cassie_mjx.envs``               -- the tasks (one module each, config beside it)
* ``cassie_mjx.randomize``          -- domain randomisation for Brax's wrappers
* ``cassie_mjx.compat``             -- workarounds: brax 0.14.2 on jax >= 0.10, XLA's CPU
                                       scheduler, MJX's Newton loop on a GPU
* ``cassie_mjx.bench``              -- the benchmark command
* ``cassie_mjx.profiling``          -- where a PPO epoch's device time goes (``bench --profile``)
"""

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" when the optional Warp backend is
# absent; it is not used here, so keep that line out of users' terminals.
with _contextlib.redirect_stdout(_io.StringIO()):
  from mujoco import mjx as _mjx  # noqa: F401

from cassie_mjx import compat as _compat  # noqa: E402  (installs the jax shim)

__version__ = "0.1.0"
