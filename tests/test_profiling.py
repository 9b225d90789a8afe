"""cassie_mjx.tools.profiling: the parts of a program read from its HLO metadata,
and a device trace summed into them (a synthetic trace in the GPU's format:
the CPU's traces carry no per-op device events)."""

import gzip
import json

import jax
import jax.numpy as jnp
import pytest

from cassie_mjx.tools import profiling


def _program():
  """A compiled program with the library's scopes: an SGD step, π_L's network
  under vmap, and a rollout with MJX-free task code."""
  def f(w, x):
    with jax.named_scope("rollout"):
      with jax.named_scope("low_level_policy"):
        h = jax.vmap(lambda v: jnp.tanh(w @ v))(x)
      r = jnp.sin(h).sum()
    with jax.named_scope("sgd"):
      g = jax.grad(lambda w: jnp.sum((w @ x.T) ** 2))(w)
    return r, w - 0.1 * g

  return jax.jit(f).lower(jnp.ones((8, 8)), jnp.ones((16, 8))).compile().as_text()


@pytest.fixture(scope="module")
def hlo():
  return _program()


def test_op_metadata_finds_the_scopes(hlo):
  """Every scope of the program names some instruction's part, vmap or not."""
  parts = {profiling.part_of(*meta) for meta in profiling.op_metadata(hlo).values()}
  assert {"π_L network", "sgd: gradient and optimiser"} <= parts
  assert profiling.part_of("jit(f)/rollout/vmap(low_level_policy)/dot_general", "") == "π_L network"
  assert profiling.part_of("jit(step)/step/forward/solve/while/body/add", "") == "physics: solver"
  assert profiling.part_of("x/fwd_position/mul", "/site-packages/mujoco/mjx/_src/collision_driver.py") \
      == "physics: collision"
  assert profiling.part_of("x/fwd_position/mul", "a/mjx/_src/math.py|b/mjx/_src/smooth.py") \
      == "physics: position stage, rest (kinematics, inertia, mass matrix)"
  assert profiling.part_of("jit(f)/add", "") == profiling.OTHER


def _trace(path, events):
  meta = [{"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/device:GPU:0"}},
          {"ph": "M", "pid": 1, "tid": 7, "name": "thread_name", "args": {"name": "Stream #7(Compute)"}},
          {"ph": "M", "pid": 9, "name": "process_name", "args": {"name": "/host:CPU"}}]
  with gzip.open(path, "wt") as f:
    json.dump({"traceEvents": meta + events}, f)


def test_summarize_sums_a_gpu_trace_into_parts(hlo, tmp_path):
  """Kernels named as the GPU names them (``fusion_3`` for ``fusion.3``, a
  CUDA graph's ``hlo_op`` replaced by the kernel's own name), host events
  left out; the busiest line's idle time and its copies to the host."""
  meta = profiling.op_metadata(hlo)
  by_part = {}
  for name, m in meta.items():
    by_part.setdefault(profiling.part_of(*m), name)
  pol, sgd = by_part["π_L network"], by_part["sgd: gradient and optimiser"]
  kernel = pol.replace(".", "_") if "." in pol else pol
  events = [
      {"ph": "X", "pid": 1, "tid": 7, "ts": 0.0, "dur": 30.0, "name": kernel, "args": {"hlo_op": "command_buffer_2"}},
      {"ph": "X", "pid": 1, "tid": 7, "ts": 40.0, "dur": 10.0, "name": "MemcpyD2H", "args": {"hlo_op": "while.5"}},
      {"ph": "X", "pid": 1, "tid": 7, "ts": 60.0, "dur": 40.0, "name": "sm90_gemm", "args": {"hlo_op": sgd}},
      {"ph": "X", "pid": 9, "tid": 1, "ts": 0.0, "dur": 999.0, "name": "PjitFunction(f)"},
  ]
  (tmp_path / "plugins").mkdir()
  _trace(tmp_path / "plugins" / "perfetto_trace.json.gz", events)
  with gzip.open(tmp_path / "program.hlo.txt.gz", "wt") as f:
    f.write(hlo)
  s = profiling.summarize(tmp_path)
  assert s["ops"] == 3 and s["device_s"] == pytest.approx(80e-6)
  assert s["parts"]["π_L network"]["s"] == pytest.approx(30e-6)
  assert s["parts"]["sgd: gradient and optimiser"]["share"] == pytest.approx(0.5)
  assert s["unmatched_s"] == pytest.approx(10e-6)  # the copy's while.5 is not in this program
  assert s["idle"] == pytest.approx({"span_s": 100e-6, "busy_s": 80e-6, "idle_s": 20e-6, "idle_share": 0.2,
                                     "host_copies": 1})
  text = profiling.format_summary(s)
  assert "idle (20.0 %), 1 device-to-host copies" in text


def test_profile_on_the_cpu_writes_its_files(tmp_path):
  """A CPU trace has no device ops: the summary says so and keeps the wall
  time; the trace and the HLO are in the folder."""
  f = jax.jit(lambda x: jnp.sin(x) @ x)
  x = jnp.ones((64, 64))
  f(x).block_until_ready()
  s = profiling.profile(lambda: f(x), tmp_path, f.lower(x).compile().as_text())
  assert s["wall_s"] > 0 and s["parts"] == {} and s["trace"].endswith(".json.gz")
  assert (tmp_path / "program.hlo.txt.gz").exists()
  assert "no device op events" in profiling.format_summary(s)
  with pytest.raises(SystemExit):
    profiling.main([str(tmp_path / "nothing")])
