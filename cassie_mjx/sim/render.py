"""Offscreen rendering of rollouts (mujoco.Renderer) to MP4/GIF and strips.

Headless machines need an OpenGL backend chosen *before* mujoco is imported:

* GPU machine:  ``MUJOCO_GL=egl``
* CPU only:     ``apt-get install libosmesa6`` and ``MUJOCO_GL=osmesa``
  (also set ``PYOPENGL_PLATFORM=osmesa``)

``render_video`` raises a ``RuntimeError`` that says this when no context can
be created.
"""

from __future__ import annotations

import pathlib

import mujoco
import numpy as np


def _renderer(model, height, width):
  try:
    return mujoco.Renderer(model, height, width)
  except Exception as e:  # GL context errors come in several types
    raise RuntimeError(
        f"offscreen rendering unavailable ({type(e).__name__}: {e}). On a GPU machine set "
        "MUJOCO_GL=egl; on a CPU-only machine install libosmesa6 and set MUJOCO_GL=osmesa "
        "PYOPENGL_PLATFORM=osmesa, before Python starts.") from None


def frames(model: mujoco.MjModel, qpos: np.ndarray, camera: str = "track", height: int = 360,
           width: int = 480, every: int = 1, mocap_pos: np.ndarray | None = None,
           mocap_quat: np.ndarray | None = None) -> list[np.ndarray]:
  """RGB frames of a (T, nq) qpos trajectory; ``mocap_pos`` (T, nmocap, 3)
  and ``mocap_quat`` (T, nmocap, 4): where the mocap bodies are and how
  they turn (a kinematic ball: ``ball.BallConfig.kinematic``)."""
  for name, x in (("mocap_pos", mocap_pos), ("mocap_quat", mocap_quat)):
    if x is not None and len(x) != len(qpos):
      raise ValueError(f"{name} has {len(x)} entries, qpos {len(qpos)}")
  data = mujoco.MjData(model)
  r = _renderer(model, height, width)
  out = []
  try:
    for t in range(0, len(qpos), every):
      data.qpos[:] = qpos[t]
      if mocap_pos is not None:
        data.mocap_pos[:] = mocap_pos[t]
      if mocap_quat is not None:
        data.mocap_quat[:] = mocap_quat[t]
      mujoco.mj_forward(model, data)
      r.update_scene(data, camera=camera)
      out.append(r.render().copy())
  finally:
    r.close()
  return out


def render_video(model, qpos, path, fps: float = 30.0, camera: str = "track", **kw) -> pathlib.Path:
  """Writes an MP4 (needs imageio-ffmpeg) or a GIF, by ``path``'s suffix."""
  import imageio.v2 as imageio  # pylint: disable=import-outside-toplevel
  path = pathlib.Path(path)
  imgs = frames(model, qpos, camera=camera, **kw)
  if path.suffix == ".gif":
    imageio.mimsave(path, imgs, duration=1.0 / fps, loop=0)
  else:
    imageio.mimsave(path, imgs, fps=fps)
  return path


def strip(model, qpos, indices, path, camera: str = "track", mocap_pos=None, mocap_quat=None,
          **kw) -> pathlib.Path:
  """A horizontal strip of frames at the given time indices (PNG)."""
  import imageio.v2 as imageio  # pylint: disable=import-outside-toplevel
  idx = list(indices)
  pick = lambda x: None if x is None else np.asarray(x)[idx]
  imgs = frames(model, np.asarray(qpos)[idx], camera=camera, mocap_pos=pick(mocap_pos),
                mocap_quat=pick(mocap_quat), **kw)
  imageio.imwrite(path, np.concatenate(imgs, axis=1))
  return pathlib.Path(path)
