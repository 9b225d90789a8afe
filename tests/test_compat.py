"""The brax 0.14.2 / jax >= 0.10 workarounds in cassie_mjx.compat: each test
shows the failure without the fix and the fixed behaviour with it."""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics
from brax.training.agents.ppo import checkpoint as brax_ppo_checkpoint
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo

from cassie_mjx import compat

def test_device_put_replicated_shim_contract():
  x = {"a": jnp.arange(3.0), "b": jnp.float32(2.0)}
  y = compat.device_put_replicated(x, jax.local_devices())
  n = len(jax.local_devices())
  assert y["a"].shape == (n, 3) and y["b"].shape == (n,)
  np.testing.assert_array_equal(np.asarray(y["a"][0]), [0.0, 1.0, 2.0])
  assert jax.device_put_replicated is not None  # installed on this jax


def test_replicated_arrays_are_sharded_like_brax_pmap_outputs():
  """Otherwise the training epoch compiles again on its second call (its own
  outputs come back with pmap's sharding, not the shim's)."""
  assert compat.PMAP_AXIS == ppo._PMAP_AXIS_NAME
  y = compat.device_put_replicated({"a": jnp.arange(3.0)}, jax.local_devices())
  out = jax.pmap(lambda t: jax.tree.map(lambda v: v + 1.0, t), axis_name=ppo._PMAP_AXIS_NAME)(y)
  assert y["a"].sharding == out["a"].sharding


def test_brax_replication_needs_the_shim(monkeypatch):
  """brax's own replication helper (the call ppo.train makes before its
  first epoch) fails on this jax without the shim and works with it."""
  from brax.training import pmap as brax_pmap
  x = {"w": jnp.ones(3)}
  assert brax_pmap.bcast_local_devices(x)["w"].shape == (1, 3)
  if compat.device_put_replicated is not getattr(jax, "device_put_replicated", None):
    pytest.skip("this jax still ships device_put_replicated")
  monkeypatch.delattr(jax, "device_put_replicated")
  with pytest.raises(AttributeError, match="device_put_replicated"):
    brax_pmap.bcast_local_devices(x)
  import inspect
  assert "jax.device_put_replicated(" in inspect.getsource(ppo.train)


@pytest.fixture(scope="module")
def trained(tiny_run):
  """(params, newest checkpoint) of the shared tiny training run."""
  from brax.training import checkpoint as brax_ckpt
  from cassie_mjx.learning import checkpoints
  ckpt = checkpoints.latest_checkpoint(tiny_run)
  return brax_ckpt.load(ckpt), ckpt


def test_brax_load_policy_fails_on_its_own_checkpoint(trained):
  _, ckpt = trained
  with pytest.raises(KeyError):
    brax_ppo_checkpoint.load_policy(ckpt)


def test_compat_load_policy_reproduces_the_trained_policy(trained):
  params, ckpt = trained
  policy = compat.load_ppo_policy(ckpt)
  # The network the run trained (hidden sizes from its config), built directly.
  net = ppo_networks.make_ppo_networks(139, 10, policy_hidden_layer_sizes=(32, 32),
                                       value_hidden_layer_sizes=(32, 32),
                                       preprocess_observations_fn=running_statistics.normalize)
  reference = ppo_networks.make_inference_fn(net)(params, deterministic=True)
  obs = jax.random.normal(jax.random.PRNGKey(0), (3, 139))
  a1, _ = policy(obs, jax.random.PRNGKey(1))
  a2, _ = reference(obs, jax.random.PRNGKey(1))
  np.testing.assert_allclose(np.asarray(a1), np.asarray(a2), atol=1e-6)


def test_load_config_names_a_missing_checkpoint(tmp_path):
  with pytest.raises(FileNotFoundError, match="ppo_network_config.json"):
    compat.load_ppo_policy(tmp_path)


def test_xla_cpu_scheduler_flag_is_set():
  import os
  assert compat.CPU_SCHEDULER_FLAG in os.environ.get("XLA_FLAGS", "")


def test_checkpoint_save_of_one_process_among_several(trained, tmp_path, monkeypatch):
  """The save that only process 0 of a multi-host run makes (orbax limited
  to the calling process, host copies of the parameters) writes a
  checkpoint that Brax loads back unchanged."""
  from cassie_mjx.learning import config as run_config
  from cassie_mjx.learning import checkpoints
  _, ckpt = trained
  config = brax_ppo_checkpoint.network_config(  # as training_run.train builds it for the tiny run
      observation_size=139, action_size=10, normalize_observations=True,
      network_factory=checkpoints._network_factory(run_config.PPOConfig(policy_hidden=(32, 32),
                                                                   value_hidden=(32, 32))))
  saved = brax_ppo_checkpoint.load(ckpt)
  monkeypatch.setattr(jax, "process_count", lambda: 2)
  compat.save_ppo_checkpoint(str(tmp_path), 1280, saved, config)
  monkeypatch.undo()
  back = brax_ppo_checkpoint.load(str(tmp_path / "000000001280"))
  for x, y in zip(jax.tree.leaves(back), jax.tree.leaves(saved), strict=True):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  name = "ppo_network_config.json"
  assert (tmp_path / "000000001280" / name).read_text() == (pathlib.Path(ckpt) / name).read_text()


def test_checkpoints_load_and_save_from_relative_paths(trained, tmp_path, monkeypatch):
  """orbax refuses relative paths (item 5): Brax's own loader fails on
  one, the compat loader and saver resolve it (``--init-from runs/<run>``)."""
  import os
  _, ckpt = trained
  monkeypatch.chdir(pathlib.Path(ckpt).parent)
  rel = pathlib.Path(ckpt).name
  with pytest.raises(ValueError, match="should be absolute"):
    brax_ppo_checkpoint.load(rel)
  params = compat.load_ppo_params(rel)
  for x, y in zip(jax.tree.leaves(params), jax.tree.leaves(trained[0]), strict=True):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  assert compat.load_ppo_policy(rel) is not None
  monkeypatch.chdir(tmp_path)
  from cassie_mjx.learning import config as run_config
  from cassie_mjx.learning import checkpoints
  config = brax_ppo_checkpoint.network_config(
      observation_size=139, action_size=10, normalize_observations=True,
      network_factory=checkpoints._network_factory(run_config.PPOConfig(policy_hidden=(32, 32),
                                                                   value_hidden=(32, 32))))
  compat.save_ppo_checkpoint("saved", 7, params, config)
  assert os.path.isfile(tmp_path / "saved" / "000000000007" / "ppo_network_config.json")


def test_epoch_opt_level_comes_from_the_environment(monkeypatch):
  """CASSIE_MJX_EPOCH_OPT_LEVEL (item 6 of compat's doc): unset, the epoch
  compiles as XLA_FLAGS say; set, at that LLVM level; anything else is an
  error that names the variable."""
  monkeypatch.delenv(compat.EPOCH_OPT_ENV, raising=False)
  assert compat.epoch_compiler_options() is None
  monkeypatch.setenv(compat.EPOCH_OPT_ENV, "1")
  assert compat.epoch_compiler_options() == {"xla_backend_optimization_level": 1}
  monkeypatch.setenv(compat.EPOCH_OPT_ENV, "fast")
  with pytest.raises(ValueError, match="CASSIE_MJX_EPOCH_OPT_LEVEL must be"):
    compat.epoch_compiler_options()


def test_brax_evaluator_runs_the_rollout_that_compile_evaluator_replaces():
  """compat.compile_evaluator swaps the Evaluator's jitted rollout for one
  compiled ahead, lowered on the env state it keeps: this fails if Brax
  stops calling it by that attribute with those arguments."""
  import inspect  # pylint: disable=import-outside-toplevel
  from brax.training import acting  # pylint: disable=import-outside-toplevel
  init, run = inspect.getsource(acting.Evaluator.__init__), inspect.getsource(acting.Evaluator.run_evaluation)
  assert "self._generate_eval_unroll = jax.jit(" in init and "self._eval_state_to_donate = " in init
  assert " ".join(run.split()).count(
      "self._generate_eval_unroll( self._eval_state_to_donate, policy_params, unroll_key )") == 1


def test_a_program_compiled_ahead_falls_back_to_its_jitted_function():
  """compat.AheadOfTime runs the compiled program for the arguments it was
  compiled for, and for others warns and runs the jitted function (which
  compiles for them) instead of failing."""
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel
  jitted = jax.jit(lambda x, k: x * 2 + k)
  call = compat.AheadOfTime(jitted.lower(jnp.ones(3), jnp.float32(1)).compile(), jitted)
  np.testing.assert_array_equal(call(jnp.arange(3.0), jnp.float32(1)), [1, 3, 5])
  assert call.compiled is not None
  with pytest.warns(UserWarning, match="does not take these arguments"):
    np.testing.assert_array_equal(call(jnp.arange(4.0), jnp.float32(0)), [0, 2, 4, 6])
  assert call.compiled is None  # the jitted function from then on
  np.testing.assert_array_equal(call(jnp.arange(3.0), jnp.float32(1)), [1, 3, 5])


def test_brax_evaluator_draws_its_keys_from_key_attribute():
  """PPO.evaluate seeds each evaluation from the training step by setting
  the private ``_key`` of Brax's Evaluator, so that a resumed run evaluates
  alike; this fails if Brax stops drawing its evaluation keys from there."""
  import inspect  # pylint: disable=import-outside-toplevel
  from brax.training import acting  # pylint: disable=import-outside-toplevel
  assert "self._key = key" in inspect.getsource(acting.Evaluator.__init__)
  assert "self._key, unroll_key = jax.random.split(self._key)" in inspect.getsource(acting.Evaluator.run_evaluation)


# -- item 8: MJX's Newton loop with a known trip count -------------------------
_TINY = """<mujoco><option timestep="0.005" iterations="4" ls_iterations="4" cone="elliptic"/>
<worldbody><geom type="plane" size="2 2 .1"/>
<body pos="0 0 0.3"><freejoint/><geom type="box" size=".1 .1 .1" mass="1"/></body></worldbody></mujoco>"""


def _tiny():
  import mujoco  # pylint: disable=import-outside-toplevel
  from mujoco import mjx  # pylint: disable=import-outside-toplevel
  mx = mjx.put_model(mujoco.MjModel.from_xml_string(_TINY))
  return mx, mjx.make_data(mx)


def _primitives(jaxpr, name: str) -> int:
  """How many ``name`` equations a jaxpr holds, its sub-jaxprs included."""
  count = 0
  for eqn in jaxpr.eqns:
    count += eqn.primitive.name == name
    for v in eqn.params.values():
      for sub in v if isinstance(v, (tuple, list)) else (v,):
        inner = getattr(sub, "jaxpr", sub)
        if hasattr(inner, "eqns"):
          count += _primitives(inner, name)
  return count


def _mjx_while_loop(monkeypatch):
  """MJX's own solve, as it is without item 8."""
  from mujoco.mjx._src import solver  # pylint: disable=import-outside-toplevel
  monkeypatch.setattr(solver, "solve", solver.solve._cassie_mjx_original)  # pylint: disable=protected-access
  monkeypatch.setattr(solver, "jax", jax)


def test_mjx_newton_loop_is_a_scan_with_mjx_s_own_steps():
  """Item 8: once compat.install() ran (tests/conftest.py), vmapped mjx.steps hold no ``while``
  (the Newton loop is a scan of opt.iterations steps); MJX's own solve holds
  one, whose predicate the GPU hands to the host each iteration. Both give
  the same states bit for bit: a box dropped from four heights (some envs
  converge before others), 40 vmapped physics steps, both loops traced into
  one program so that it compiles once."""
  from mujoco import mjx  # pylint: disable=import-outside-toplevel
  mx, d = _tiny()
  z0 = jnp.array([0.1, 0.12, 0.2, 0.4])

  def roll(z):
    start = d.replace(qpos=d.qpos.at[2].set(z).at[3].set(1.0), qvel=d.qvel.at[0].set(z))
    return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), start, None, length=40)[0]

  assert compat.solver_loop_installed()
  assert _primitives(jax.make_jaxpr(jax.vmap(roll))(z0).jaxpr, "while") == 0

  def both(z):
    ours = jax.vmap(roll)(z)
    with pytest.MonkeyPatch.context() as mp:  # MJX's own loop for the second trace
      _mjx_while_loop(mp)
      assert _primitives(jax.make_jaxpr(jax.vmap(roll))(z).jaxpr, "while") >= 1  # really MJX's loop
      theirs = jax.vmap(roll)(z)
    return ours, theirs

  ours, theirs = jax.jit(both)(z0)
  assert compat.solver_loop_installed()  # the context put item 8 back
  assert float(ours.qpos[0, 2]) < 0.11  # the first box rests on the floor: contacts were solved
  np.testing.assert_array_equal(np.asarray(ours.qpos), np.asarray(theirs.qpos))
  np.testing.assert_array_equal(np.asarray(ours.qvel), np.asarray(theirs.qvel))


def test_bounded_while_loop_is_the_while_loop():
  """compat.bounded_while_loop gives lax.while_loop's result, batched (each
  env stopping at its own step) and not."""
  def cond(c):
    return c[0] < c[1]

  def body(c):
    return c[0] + 1, c[1], c[2] * 1.5 + c[0]

  starts = (jnp.array([0, 2, 5]), jnp.array([3, 4, 5]), jnp.array([1.0, 2.0, 3.0]))
  want = jax.vmap(lambda *c: jax.lax.while_loop(cond, body, c))(*starts)
  got = jax.vmap(lambda *c: compat.bounded_while_loop(cond, body, c, 6))(*starts)
  for w, g in zip(want, got):
    np.testing.assert_array_equal(np.asarray(w), np.asarray(g))
  one = (jnp.int32(1), jnp.int32(4), jnp.float32(2.0))
  np.testing.assert_array_equal(np.asarray(jax.lax.while_loop(cond, body, one)[2]),
                                np.asarray(jax.jit(lambda c: compat.bounded_while_loop(cond, body, c, 3))(one)[2]))


def test_mjx_solver_while_loop_opt_out():
  """CASSIE_MJX_SOLVER_WHILE_LOOP=1 keeps MJX's own loop (read by compat.install)."""
  import os  # pylint: disable=import-outside-toplevel
  import subprocess  # pylint: disable=import-outside-toplevel
  import sys  # pylint: disable=import-outside-toplevel
  assert compat.solver_loop_installed()  # this process: tests/conftest.py installed it
  code = "from cassie_mjx import compat; compat.install(); print(compat.solver_loop_installed())"
  env = dict(os.environ, **{compat.SOLVER_WHILE_ENV: "1"})
  out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
  assert out.stdout.strip().splitlines()[-1] == "False", out.stderr[-500:]
