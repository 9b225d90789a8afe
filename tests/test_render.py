"""Offscreen renders: the kinematic ball is drawn where ``mocap_pos`` puts it,
and a machine without OpenGL gets an error that says what to install."""

import os

import numpy as np
import pytest

from cassie_mjx.sim import ball, render, robot, scene

KINEMATIC = scene.SceneConfig(ball=ball.BallConfig(friction=(0.8, 0.005, 0.0), kinematic=True))


def test_frames_refuse_mocap_positions_of_another_length():
  m = scene.make_model(KINEMATIC)
  qpos = np.tile(m.key_qpos[0], (3, 1))
  with pytest.raises(ValueError, match="mocap_pos has 2 entries, qpos 3"):
    render.frames(m, qpos, mocap_pos=np.zeros((2, 1, 3)))


@pytest.mark.filterwarnings("ignore::glfw.GLFWError")  # GLFW's own complaints on a machine without a display
def test_kinematic_ball_is_drawn_at_its_mocap_position():
  m = scene.make_model(KINEMATIC)
  lay = robot.Layout.from_model(m)
  qpos = np.tile(m.key_qpos[0], (2, 1))
  parked = m.key_mpos[0].reshape(1, 3)  # 20 m away: out of the tracking camera's view
  near = np.array([[0.8, 0.0, lay.ball_radius]])  # in front of Cassie
  try:
    imgs = render.frames(m, qpos, height=64, width=64, mocap_pos=np.stack([parked, near]))
  except RuntimeError as e:  # no OpenGL on this machine
    assert os.environ.get("MUJOCO_GL") != "osmesa", f"OSMesa is installed (conftest), yet rendering failed: {e}"
    assert "MUJOCO_GL" in str(e)
    return
  assert imgs[0].shape == (64, 64, 3)
  assert np.abs(imgs[0].astype(int) - imgs[1].astype(int)).sum() > 0, "the ball did not move in the picture"
