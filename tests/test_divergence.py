"""The divergence counter (cassie_mjx.tools.divergence) counts what training sees."""

import jax.numpy as jnp
import pytest

from cassie_mjx.tasks.low_level import env as low_level
from cassie_mjx.tools import divergence


def test_physics_that_turns_nan_is_reset_counted_and_never_reaches_the_learner(monkeypatch):
  # The physics of every env turns NaN from its second control step on (sim
  # time > 0.05 s): each episode must then end at its 2nd step, be reset by
  # Brax's auto-reset (time back to 0) and be counted, with zeroed obs/reward.
  real = low_level.LowLevel.physics_step

  def nan_after_50ms(self, *args):
    d = real(self, *args)
    return d.replace(qvel=jnp.where(d.time > 0.05, jnp.nan, d.qvel))

  monkeypatch.setattr(low_level.LowLevel, "physics_step", nan_after_50ms)
  _, wrapped = divergence.make_env(divergence.DEFAULT_CONFIG, 2, ["env.start_mid_hop=0.0"])
  out = divergence.count(wrapped, divergence.random_actions, n_envs=2, n_steps=6, chunk=6, progress=False)
  assert out["env_steps"] == 12
  assert out["forced_resets"] == 6  # steps 2, 4, 6 of both envs
  assert out["episodes_ended"] == 6
  assert out["nonfinite_obs"] == 0 and out["nonfinite_reward"] == 0


def test_cli_rejects_bad_sizes_and_foreign_configs(capsys):
  with pytest.raises(SystemExit):
    divergence.main(["--envs", "0"])
  assert "--envs" in capsys.readouterr().err
  with pytest.raises(SystemExit):
    divergence.main(["--config", str(divergence.ROOT / "configs" / "dodge_setup1.yaml")])
  assert "low_level task" in capsys.readouterr().err
