"""cassie-mjx: hierarchical RL for the Cassie biped in MuJoCo MJX.

Layout (one concept, one place; one folder a layer, one folder a task)::

    cassie_mjx/
      config.py compat.py cache.py shipped.py policy.py
                   the base every layer may use: configs as data, the
                   workarounds (brax 0.14.2 on jax >= 0.10, XLA's CPU
                   scheduler, MJX's Newton loop on a GPU), the compilation
                   cache, the shipped policies' manifest, the frozen policy
                   format
      sim/         the robot and its world: build_cassie (generates
                   assets/cassie.xml), scene (floor, contact pairs, solver
                   options), ball, robot (state layout, sensors), rotations
                   (quaternions), randomize (domain randomisation for Brax's
                   wrappers), render
      tasks/       the registry (TASKS, get, load, default_config,
                   env_config) and base; one folder a task:
        pd_stand/    env
        low_level/   env, reference (the hop reference), evaluate
        dodge/       env, scripted (the scripted π_H), evaluate, oracle
      learning/    ppo, config (a run's config), checkpoints, run (one
                   training run), curriculum, distill (behaviour cloning),
                   curves (learning curves)
      tools/       the commands and what only they use: train, evaluate,
                   eval_low_level, bench, profiling (``bench --profile``),
                   sim2sim, divergence, foreign, convert_torch

The layers depend one way: base <- sim <- tasks <- learning <- tools. A
module imports modules of its own layer and of the layers below it only,
with no import cycles, and imports the package's modules at its top
(``tests/test_layers.py`` checks it).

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
