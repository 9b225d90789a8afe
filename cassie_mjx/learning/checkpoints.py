"""A run's checkpoints and policies: the newest complete checkpoint, the
warm starts of ``--init-from`` (a checkpoint, a run, a policy folder), the
network config Brax stores beside the parameters, the exported policy
folder (``RUN/policy``, with its ``task.yaml``) and the marker of a run
that ended for good (``finished.json``).
"""

from __future__ import annotations

import functools
import pathlib

import jax
import jax.numpy as jnp
import yaml

from cassie_mjx import compat, shipped, tasks
from cassie_mjx import config as cfgmod
from cassie_mjx import policy as policy_io
from cassie_mjx.learning import config as run_config
from cassie_mjx.learning import ppo

def latest_checkpoint(run_dir: pathlib.Path) -> pathlib.Path | None:
  """Newest *complete* checkpoint: Brax's parameters finalised by orbax, the
  network config and, once any checkpoint of the run holds a finalised
  training state (``ppo.STATE_DIR``, written last), that too -- so a run
  killed between writing a checkpoint's parameters and its training state
  resumes exactly from the one before. (Checkpoints of Brax's own
  ``ppo.train`` hold parameters only.)"""
  import orbax.checkpoint as ocp  # pylint: disable=import-outside-toplevel
  root = pathlib.Path(run_dir) / "checkpoints"
  if not root.is_dir():
    return None
  done = [p for p in root.iterdir() if p.is_dir() and p.name.isdigit() and is_checkpoint(p)
          and ocp.step.is_path_finalized(p)]
  whole = [p for p in done if ppo.state_saved(p)]
  done = whole or done
  return max(done, key=lambda p: int(p.name)) if done else None


def init_checkpoint(path) -> pathlib.Path:
  """The folder ``--init-from`` names: a checkpoint folder itself, a run
  directory's newest complete checkpoint, or a policy folder (a path or a
  shipped policy's name: ``cassie_mjx.policy.folder``)."""
  name = str(path)
  path = shipped.folder(name) if shipped.is_shipped(name) else pathlib.Path(name)
  if is_checkpoint(path):
    return path
  found = latest_checkpoint(path) if path.is_dir() else None
  if found is None and (path / "network.json").is_file():
    return path
  if found is None:
    raise cfgmod.ConfigError(f"--init-from {name}: neither a checkpoint folder (ppo_network_config.json), "
                             "a run directory with a complete checkpoint, a policy folder (network.json) "
                             f"nor a shipped policy ({', '.join(shipped.names())})")
  return found


# A policy folder stores its normaliser's mean and std, not how many
# observations they summarise; a warm start from one counts them as this
# many, so that ppo.update_normalizer moves them as it would a long run's.
WARM_START_COUNT = 10**8


def policy_warm_start(folder, fresh, obs_clip: float = 0.0):
  """(normaliser, policy, value) as Brax's checkpoints hold them, from a
  policy folder: its normaliser (counted as :data:`WARM_START_COUNT`
  observations) and policy network, and ``fresh``'s value network (the
  ``(normaliser, policy, value)`` of a fresh start: a policy folder holds
  no value network). ``obs_clip``: the run's ``ppo.obs_clip``, which must
  be the policy's. Raises ValueError naming what does not fit."""
  spec, bundle = policy_io.load(folder)
  if (spec.kind, spec.output, spec.activation) != ("mlp", "tanh_normal", "swish"):
    raise ValueError(f"{folder}: a warm start needs a Brax PPO policy (an mlp with tanh_normal output and "
                     f"swish activation), this one is {spec.kind}, {spec.output}, {spec.activation}")
  if spec.obs_clip != float(obs_clip):
    raise ValueError(f"{folder}: the policy clips normalised observations at {spec.obs_clip:g}, "
                     f"ppo.obs_clip is {float(obs_clip):g} (set ppo.obs_clip={spec.obs_clip:g})")
  norm, _, value = fresh
  dtype = jnp.asarray(norm.mean).dtype
  mean = jnp.asarray(bundle["normalizer"]["mean"], dtype)
  std = jnp.asarray(bundle["normalizer"]["std"], dtype)
  if mean.shape != jnp.shape(norm.mean):
    raise ValueError(f"{folder}: the policy observes {mean.shape[-1]} numbers, this run's env "
                     f"{jnp.shape(norm.mean)[-1]}")
  count = (type(norm.count)(hi=0, lo=WARM_START_COUNT) if hasattr(norm.count, "hi")
           else jnp.asarray(WARM_START_COUNT, jnp.asarray(norm.count).dtype))
  norm = norm.replace(count=count, mean=mean, std=std, summed_variance=jnp.square(std) * WARM_START_COUNT)
  return norm, {"params": jax.tree.map(jnp.asarray, bundle["params"])}, value


def checkpoint_config(env, ppo_cfg: run_config.PPOConfig):
  """The network config Brax's checkpoints store beside the parameters
  (what ``--init-from`` and the policy loaders read)."""
  from brax.training.agents.ppo import checkpoint as ppo_ckpt
  return ppo_ckpt.network_config(observation_size=env.observation_size, action_size=env.action_size,
                                 normalize_observations=ppo_cfg.normalize_observations,
                                 network_factory=_network_factory(ppo_cfg))


def _network_factory(ppo_cfg: run_config.PPOConfig):
  from brax.training.agents.ppo import networks as ppo_networks
  make = functools.partial(ppo_networks.make_ppo_networks,
                           policy_hidden_layer_sizes=tuple(ppo_cfg.policy_hidden),
                           value_hidden_layer_sizes=tuple(ppo_cfg.value_hidden),
                           init_noise_std=ppo_cfg.init_noise_std)
  if not ppo_cfg.obs_clip:
    return make
  clip = float(ppo_cfg.obs_clip)

  def factory(observation_size, action_size, preprocess_observations_fn=lambda x, _: x, **kwargs):
    # Brax passes its normaliser here; the clip follows it (cassie_mjx.policy
    # applies the same clip to an exported policy: PolicySpec.obs_clip).
    def preprocess(obs, params):
      return jnp.clip(preprocess_observations_fn(obs, params), -clip, clip)
    return make(observation_size, action_size, preprocess_observations_fn=preprocess, **kwargs)

  return factory


def export_policy(run_dir: pathlib.Path, params, env, cfg: run_config.TrainConfig) -> pathlib.Path:
  """Writes the final policy as a ``cassie_mjx.policy`` folder
  (``run_dir/policy``), with the task and env config it was trained on
  (``task.yaml``: what its actions mean)."""
  spec, bundle = policy_io.from_brax(params, env.observation_size, env.action_size,
                                     cfg.ppo.policy_hidden, obs_clip=cfg.ppo.obs_clip)
  out = policy_io.save(run_dir / "policy", spec, bundle)
  (out / policy_io.TASK_FILE).write_text(yaml.safe_dump({"task": cfg.task, "env": cfg.env}, sort_keys=False))
  return out


def is_checkpoint(path) -> bool:
  """Whether ``path`` is one checkpoint folder of a run (RUN/checkpoints/STEP)."""
  return (pathlib.Path(path) / "ppo_network_config.json").is_file()


def export_checkpoint(checkpoint, out_dir) -> pathlib.Path:
  """The policy of one checkpoint of a run (``RUN/checkpoints/STEP``, not
  only the run's last one) as a policy folder ``out_dir/policy``, exactly as
  :func:`export_policy` writes it at the end of a run, with the run's task
  and env config from ``RUN/config.yaml``: ``eval.py`` and
  ``cassie_mjx.tools.eval_low_level`` evaluate checkpoints through it."""
  checkpoint = pathlib.Path(checkpoint)
  if not is_checkpoint(checkpoint):
    raise FileNotFoundError(f"{checkpoint} is not a checkpoint folder (no ppo_network_config.json)")
  cfg_file = checkpoint.parent.parent / "config.yaml"
  if not cfg_file.is_file():
    raise FileNotFoundError(f"checkpoint {checkpoint}: its run's {cfg_file} is missing "
                            "(a checkpoint is read with the config of the run it belongs to)")
  cfg, env_cfg = run_config.resolve(cfgmod.load_yaml(cfg_file))
  env = tasks.get(cfg.task)[0](env_cfg)
  return export_policy(pathlib.Path(out_dir), compat.load_ppo_params(checkpoint), env, cfg)


FINISHED = "finished.json"


def is_finished(run_dir: pathlib.Path) -> bool:
  """Whether a run ended for good (all steps, or its stop target reached)."""
  return (pathlib.Path(run_dir) / FINISHED).is_file()
