"""Exported policies act as the network Brax PPO trained, normaliser and
observation clip (``ppo.obs_clip``) included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from cassie_mjx import policy as policy_io
from cassie_mjx.learning import checkpoints
from cassie_mjx.learning import config as run_config


def _brax_params(obs_size, clip):
  cfg = run_config.PPOConfig(policy_hidden=(16, 16), value_hidden=(16, 16), obs_clip=clip)
  net = checkpoints._network_factory(cfg)(obs_size, 3, preprocess_observations_fn=running_statistics.normalize)  # pylint: disable=protected-access
  key = jax.random.PRNGKey(0)
  norm = running_statistics.init_state(jax.ShapeDtypeStruct((obs_size,), jnp.float32))
  # One input whose running std is still tiny, as for a history slot that
  # was always zero in the first batch.
  std = jnp.ones(obs_size).at[0].set(1e-6)
  norm = norm.replace(mean=jnp.zeros(obs_size), std=std)
  params = (norm, net.policy_network.init(key), net.value_network.init(key))
  return net, params


@pytest.mark.parametrize("clip", [0.0, 5.0])
def test_exported_policy_matches_brax_inference(clip, tmp_path):
  net, params = _brax_params(6, clip)
  brax_act = ppo_networks.make_inference_fn(net)(params, deterministic=True)
  spec, bundle = policy_io.from_brax(params, 6, 3, (16, 16), obs_clip=clip)
  policy_io.save(tmp_path / "pol", spec, bundle)
  ours = policy_io.load_frozen(tmp_path / "pol")
  assert ours.spec.obs_clip == clip
  obs = jax.random.normal(jax.random.PRNGKey(1), (4, 6)).at[:, 0].set(0.3)  # 3e5 std from the mean
  a_brax, _ = brax_act(obs, jax.random.PRNGKey(2))
  np.testing.assert_allclose(np.asarray(ours(obs)), np.asarray(a_brax), atol=1e-5)


def test_obs_clip_bounds_the_network_input():
  spec = policy_io.PolicySpec(observation_size=2, action_size=1, hidden=(4,), obs_clip=5.0)
  bundle = {"normalizer": {"mean": np.zeros(2), "std": np.array([1e-6, 1.0])}}
  x = policy_io.normalize(spec, bundle, jnp.array([0.3, -7.0]))
  np.testing.assert_allclose(np.asarray(x), [5.0, -5.0])
  unclipped = policy_io.normalize(policy_io.PolicySpec(2, 1, (4,)), bundle, jnp.array([0.3, -7.0]))
  np.testing.assert_allclose(np.asarray(unclipped), [3e5, -7.0], rtol=1e-5)
  with pytest.raises(ValueError, match="obs_clip must be >= 0"):
    policy_io.PolicySpec(observation_size=2, action_size=1, hidden=(4,), obs_clip=-1.0)
  with pytest.raises(ValueError, match="ppo.obs_clip must be >= 0"):
    run_config.PPOConfig(obs_clip=-1.0)


def test_warm_start_std_sets_the_sampled_std_and_keeps_the_mean():
  """ppo.warm_start_std: Brax's own tanh-normal sees the set std in every
  state; the deterministic action, the normaliser and the value network
  stay as they were."""
  from cassie_mjx.learning import ppo
  net, params = _brax_params(6, 0.0)
  params = (params[0], jax.tree.map(lambda x: x + 0.1, params[1]), params[2])  # the std half now varies
  new = ppo.with_constant_std(params, 0.05, 3)
  obs = jax.random.normal(jax.random.PRNGKey(3), (5, 6))
  raw = lambda p: net.policy_network.apply(p[0], p[1], obs)  # noqa: E731
  dist = net.parametric_action_distribution
  scale = lambda p: dist.create_dist(raw(p)).scale  # noqa: E731  (softplus + min_std, Brax's code)
  assert float(jnp.std(scale(params))) > 1e-4  # it varied with the state before
  np.testing.assert_allclose(np.asarray(scale(new)), 0.05, rtol=1e-5)
  np.testing.assert_allclose(np.asarray(raw(new)[:, :3]), np.asarray(raw(params)[:, :3]), atol=1e-6)
  for a, b in zip(jax.tree.leaves((params[0], params[2])), jax.tree.leaves((new[0], new[2])), strict=True):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  with pytest.raises(ValueError, match="last layer 'hidden_2' has 6 outputs; a tanh-normal head over 4"):
    ppo.with_constant_std(params, 0.05, 4)
  with pytest.raises(ValueError, match=r"ppo.warm_start_std must be 0 .* or in \[0.01, 10\], got -1"):
    run_config.PPOConfig(warm_start_std=-1.0)


def test_the_manifest_names_every_shipped_folder_and_its_role():
  """cassie_mjx/assets/policies/manifest.yaml (read through
  importlib.resources) lists exactly the folders that ship; each folder
  is a policy of its entry's role with a README that gives its figure,
  the card that measured it and the command that measures it."""
  import yaml  # pylint: disable=import-outside-toplevel
  from cassie_mjx import shipped  # pylint: disable=import-outside-toplevel
  folders = {p.name for p in policy_io.ASSETS.iterdir() if p.is_dir()}
  assert folders == set(shipped.names())
  assert shipped.default_low_level() == "low_level_pendulum"
  assert [shipped.high_level(s) for s in shipped.SETUPS] == ["dodge_setup1", "dodge_setup2", "dodge_setup3"]
  for name, entry in shipped.policies().items():
    folder = policy_io.folder(name)
    assert folder == policy_io.ASSETS / name == shipped.folder(name)
    spec, _ = policy_io.load(name)
    task = yaml.safe_load((folder / "task.yaml").read_text())["task"]
    assert task == {"low_level": "low_level", "high_level": "dodge"}[entry.role], name
    assert spec.action_size == (10 if entry.role == "low_level" else 4), name
    readme = (folder / "README.md").read_text()
    assert readme.startswith(f"# {name}: "), name
    assert entry.evaluate in readme and entry.device in readme and entry.record in readme, name
    assert "session" not in readme.lower(), name
  with pytest.raises(ValueError, match="'low_level' is not a shipped policy; the package ships low_level_pendulum, "):
    shipped.get("low_level")


def test_a_shipped_name_is_the_shipped_folder_and_a_path_is_a_path(tmp_path, monkeypatch):
  """A manifest name (or shipped:<name>) is the package's folder even where
  a folder of that name exists; ./<name> is that folder."""
  import pathlib  # pylint: disable=import-outside-toplevel
  monkeypatch.chdir(tmp_path)
  (tmp_path / "dodge_setup3").mkdir()
  shipped_folder = policy_io.ASSETS / "dodge_setup3"
  assert policy_io.folder("dodge_setup3") == policy_io.folder("shipped:dodge_setup3") == shipped_folder
  assert policy_io.folder("./dodge_setup3") == pathlib.Path("./dodge_setup3")
  assert policy_io.portable_name("./dodge_setup3") == "./dodge_setup3"
  with pytest.raises(FileNotFoundError, match="policy folder dodge_setup9 has no network.json"):
    policy_io.load("dodge_setup9")


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.pop("default_low_level"), "expected the keys default_low_level and policies"),
    (lambda m: m["policies"]["dodge_setup1"].update(role="pi_high"),
     "policies.dodge_setup1.role must be one of low_level, high_level, got 'pi_high'"),
    (lambda m: m["policies"]["dodge_setup2"].pop("figure"), "policies.dodge_setup2: missing figure"),
    (lambda m: m["policies"]["low_level_pendulum"].update(colour="red"),
     "policies.low_level_pendulum: unknown key colour"),
    (lambda m: m["policies"]["dodge_setup3"].update(setup=4), "policies.dodge_setup3.setup must be 1, 2 or 3, got 4"),
    (lambda m: m["policies"]["dodge_setup3"].update(setup=1), "setup 1 needs exactly one high_level policy"),
    (lambda m: m["policies"]["dodge_setup1"].update(low_level="dodge_setup2"),
     "policies.dodge_setup1.low_level: 'dodge_setup2' is not a low_level entry"),
    (lambda m: m["policies"]["dodge_setup1"].update(teacher={"lead": 0.3}), "policies.dodge_setup1.teacher must map"),
    (lambda m: m.update(default_low_level="dodge_setup1"), "default_low_level 'dodge_setup1' is not a low_level entry"),
])
def test_a_broken_manifest_is_refused_naming_the_entry(edit, message):
  import copy  # pylint: disable=import-outside-toplevel
  import importlib.resources  # pylint: disable=import-outside-toplevel
  import yaml  # pylint: disable=import-outside-toplevel
  from cassie_mjx import shipped  # pylint: disable=import-outside-toplevel
  data = yaml.safe_load(importlib.resources.files("cassie_mjx").joinpath("assets", "policies", shipped.MANIFEST)
                        .read_text("utf-8"))
  shipped.parse(copy.deepcopy(data))  # the shipped one is valid
  edit(data)
  with pytest.raises(ValueError) as e:
    shipped.parse(data)
  assert message in str(e.value)
