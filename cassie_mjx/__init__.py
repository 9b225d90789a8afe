"""cassie-mjx: hierarchical RL for the Cassie biped in MuJoCo MJX.

Layout (one concept, one place):

* ``cassie_mjx.model.build_cassie`` -- the robot (generates assets/cassie.xml)
* ``cassie_mjx.scene``              -- floor, contact pairs, solver options
* ``cassie_mjx.ball``               -- the ball: its config, body and pairs, state, touches and path
* ``cassie_mjx.robot``              -- state layout and sensor functions
* ``cassie_mjx.envs``               -- the tasks (one module each, config beside it)
* ``cassie_mjx.randomize``          -- domain randomisation for Brax's wrappers
* ``cassie_mjx.compat``             -- workarounds: brax 0.14.2 on jax >= 0.10, XLA's CPU
                                       scheduler, MJX's Newton loop on a GPU
* ``cassie_mjx.bench``              -- the benchmark command
* ``cassie_mjx.profiling``          -- where a PPO epoch's device time goes (``bench --profile``)

The modules form four layers. A module imports modules of its own layer and
of the layers below it only, with no import cycles, and imports the
package's modules at its top (``tests/test_layers.py`` holds the exact
assignment and checks it):

* simulation -- the robot and its world (``model``, ``scene``, ``ball``, ``robot``,
  ``reference``, ``randomize``), configs as data (``config``), the frozen
  policy format and the shipped policies (``policy``, ``shipped``), the
  workarounds and the compilation cache (``compat``, ``cache``);
* tasks -- the envs (``envs``: the registry, ``base``, ``pd_stand``,
  ``low_level``, ``dodge``) and the dodging task's scripted π_H
  (``envs.scripted``);
* learning -- PPO (``ppo``), one training run (``training``), behaviour
  cloning (``distill``), curricula (``curriculum``), learning curves
  (``curves``);
* tools -- the commands and what only they use: training (``train``),
  evaluation (``evaluate``, ``eval_dodge``, ``eval_low_level``), benchmarks
  and checks (``bench``, ``profiling``, ``sim2sim``, ``divergence``,
  ``oracle``), foreign policies (``foreign``, ``convert_torch``) and
  rendering (``render``).

Importing the package or any of its modules changes no global state
(``XLA_FLAGS``, the ``jax`` namespace, MJX's functions). The workarounds that
do are installed by one call, first thing, before any jax computation::

    from cassie_mjx import compat
    compat.install()

The commands (``train.py``, ``eval.py``, ``python -m cassie_mjx.X``), the
scripts, the tests and the notebook make it; ``cassie_mjx/compat.py`` says
what it installs and when code of your own needs it.
"""

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" when the optional Warp backend is
# absent; it is not used here, so keep that line out of users' terminals.
with _contextlib.redirect_stdout(_io.StringIO()):
  from mujoco import mjx as _mjx  # noqa: F401

__version__ = "0.1.0"
