"""Where a compiled program's device time goes, from a JAX profiler trace.

    summary = profiling.profile(lambda: run_once(), "prof/", compiled.as_text())
    print(profiling.format_summary(summary))

:func:`profile` runs a function under ``jax.profiler.trace`` (with the
Perfetto JSON trace beside the XPlane file), writes the compiled program's
HLO text beside it, and sums the device's op time by *part*
(:data:`PARTS`, first match wins). A part comes from each op's HLO
metadata: the named scopes the library puts around the pieces of an epoch
(``rollout``, ``low_level_policy``, ``policy_sampling``, ``fresh_reset``,
``normalizer``, ``sgd``), MJX's own scopes inside the physics (``solve``,
``fwd_position``, ``fwd_velocity``, the integrator) and the MJX module of
the op's innermost frame (``collision_*``, ``constraint``). The summary
also holds the busiest device line's idle time between ops and its copies
to the host (:func:`idle`), and the 25 costliest ops.

Only what the device ran counts: each device's "XLA Ops" line where the
trace has one, else the kernels and copies on its streams (a GPU's). A CPU
trace has no per-op device events in jax 0.10-0.11, so there the summary
holds the wall time of the traced call only and ``parts`` is empty. The raw
files stay in the folder; ``python -m cassie_mjx.tools.profiling FOLDER ...
[--plot F.png] [--json F]`` summarises them again.
"""

from __future__ import annotations

import glob
import gzip
import json
import os
import pathlib
import re
import time
import typing
from typing import Callable

import jax

from cassie_mjx import compat

# (part, test on (op_name, source_file)), first match wins. The scopes are
# set in cassie_mjx.learning.ppo and the envs; source files are MJX 3.17's modules.
PARTS: tuple[tuple[str, Callable[[str, str], bool]], ...] = (
    ("sgd: gradient and optimiser", lambda op, src: _scoped(op, "sgd")),
    ("normalizer", lambda op, src: _scoped(op, "normalizer")),
    ("fresh resets", lambda op, src: _scoped(op, "fresh_reset")),
    ("π_L network", lambda op, src: _scoped(op, "low_level_policy")),
    ("policy sampling", lambda op, src: _scoped(op, "policy_sampling")),
    ("physics: solver", lambda op, src: _scoped(op, "solve") or _mjx(src) == "solver"),
    ("physics: collision", lambda op, src: _mjx(src).startswith("collision")),
    ("physics: constraint rows", lambda op, src: _mjx(src) == "constraint"),
    ("physics: position stage, rest (kinematics, inertia, mass matrix)", lambda op, src: _scoped(op, "fwd_position")),
    ("physics: velocity stage", lambda op, src: _scoped(op, "fwd_velocity")),
    ("physics: actuation, acceleration, integration", lambda op, src: any(
        _scoped(op, n) for n in ("fwd_actuation", "fwd_acceleration", "euler", "implicit"))),
    ("physics: other MJX", lambda op, src: _mjx(src) != "" or "jit(step)" in op),
    ("task code (cassie_mjx)", lambda op, src: "cassie_mjx/" in src),
    ("rollout: other", lambda op, src: _scoped(op, "rollout")),
)
OTHER = "other (outside the scopes)"


def _scoped(op: str, scope: str) -> bool:
  """Whether an op's name stack has the named scope ``scope`` (also as
  transformed, e.g. ``vmap(scope)``)."""
  return any(seg == scope or seg.endswith(f"({scope})") for seg in op.split("/"))


def _mjx(src: str) -> str:
  """The MJX module (``solver``, ``smooth``, ...) of an op's innermost MJX
  frame, skipping its helpers (``math``, ``scan``, ``support``), or ''."""
  frames = [f for f in src.split("|") if "mjx/_src/" in f]
  for f in frames:
    mod = f.rsplit("/", 1)[-1].removesuffix(".py")
    if mod not in ("math", "scan", "support"):
      return mod
  return frames[0].rsplit("/", 1)[-1].removesuffix(".py") if frames else ""

_META = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=.*?metadata=\{([^}]*)\}')
_FIELD = re.compile(r'(\w+)=(?:"((?:[^"\\]|\\.)*)"|(\d+))')


def _table(text: str, name: str) -> dict[int, str]:
  """A numbered section of an HLO module's text (``FileNames``,
  ``FunctionNames``, ``FileLocations``, ``StackFrames``): {id: rest of line}."""
  i = text.find("\n" + name + "\n")
  out = {}
  if i < 0:
    return out
  for line in text[i + len(name) + 2:].splitlines():
    m = re.match(r"^(\d+) (.*)$", line)
    if not m:
      break
    out[int(m.group(1))] = m.group(2).strip().strip('"')
  return out


def _frames(text: str) -> Callable[[int], str]:
  """stack frame id -> its source files, innermost first, joined by '|'
  (XLA prints an op's call stack as a frame id into the module's tables)."""
  files, locs, frames = (_table(text, n) for n in ("FileNames", "FileLocations", "StackFrames"))
  memo: dict[int, str] = {}

  def chain(start: int) -> str:
    if start in memo:
      return memo[start]
    out, seen, fid = [], set(), start
    while fid in frames and fid not in seen:
      seen.add(fid)
      f = dict(re.findall(r"(\w+)=(\d+)", frames[fid]))
      loc = dict(re.findall(r"(\w+)=(\d+)", locs.get(int(f.get("file_location_id", 0)), "")))
      out.append(files.get(int(loc.get("file_name_id", 0)), ""))
      parent = int(f.get("parent_frame_id", 0))
      if parent == fid:  # a root frame points at itself
        break
      fid = parent
    memo[start] = "|".join(out)
    return memo[start]

  return chain


def op_metadata(hlo_text: str) -> dict[str, tuple[str, str]]:
  """{HLO instruction name: (op_name, source files)} of every instruction
  with metadata in ``hlo_text`` (a compiled program's ``as_text()``). The
  source files are the op's call stack, innermost first, joined by '|'
  (from ``stack_frame_id`` and the module's frame tables, or a plain
  ``source_file``). A fusion without metadata of its own gets its fused
  computation's first instruction's."""
  chain = _frames(hlo_text)
  out, fused_first, pending = {}, {}, {}
  comp = None
  for line in hlo_text.splitlines():
    head = re.match(r"^\s*(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$", line)
    if head and "=" not in line.split("{")[0]:
      comp = head.group(1)
      continue
    m = _META.match(line)
    if m:
      fields = {k: a or b for k, a, b in _FIELD.findall(m.group(2))}
      src = fields.get("source_file", "")
      if "stack_frame_id" in fields:
        src = chain(int(fields["stack_frame_id"])) or src
      meta = (fields.get("op_name", ""), src)
      out[m.group(1)] = meta
      if comp is not None and comp not in fused_first and (meta[0] or meta[1]):
        fused_first[comp] = meta
    call = re.search(r"calls=%?([\w.\-]+)", line)
    lhs = re.match(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=", line)
    if call and lhs and lhs.group(1) not in out:
      pending[lhs.group(1)] = call.group(1)
  for name, comp in pending.items():
    if comp in fused_first:
      out[name] = fused_first[comp]
  return out


def part_of(op_name: str, source_file: str) -> str:
  for part, test in PARTS:
    if test(op_name, source_file):
      return part
  return OTHER


def _trace_file(folder) -> str | None:
  files = sorted(glob.glob(os.path.join(str(folder), "**", "perfetto_trace.json.gz"), recursive=True))
  files = files or sorted(glob.glob(os.path.join(str(folder), "**", "*.trace.json.gz"), recursive=True))
  return files[-1] if files else None


class Op(typing.NamedTuple):
  """One op a device ran: its HLO instruction name, start and duration
  (microseconds), the device line (pid, tid) it ran on and the trace
  event's own name (a kernel's, or ``MemcpyD2H`` for a copy to the host)."""
  name: str
  ts: float
  dur: float
  line: tuple
  event: str = ""


def device_ops(trace_path: str) -> list[Op]:
  """Every op the devices ran in a Perfetto trace: each device's "XLA Ops"
  line where it has one, else the kernels and copies on its streams, named
  by their ``hlo_op`` (a kernel replayed inside a CUDA graph, whose
  ``hlo_op`` is the graph's, by its own name, the fusion's)."""
  with gzip.open(trace_path, "rt") as f:
    data = json.load(f)
  events = data["traceEvents"] if isinstance(data, dict) else data
  procs, threads = {}, {}
  for e in events:
    if e.get("ph") == "M" and e.get("name") == "process_name":
      procs[e["pid"]] = e["args"]["name"]
    elif e.get("ph") == "M" and e.get("name") == "thread_name":
      threads[(e["pid"], e.get("tid"))] = e["args"]["name"]
  devices = {pid for pid, name in procs.items() if "/device:" in name}
  op_lines = {(pid, tid) for (pid, tid), name in threads.items() if pid in devices and name == "XLA Ops"}
  with_op_line = {pid for pid, _ in op_lines}
  out = []
  for e in events:
    if e.get("ph") != "X" or e.get("pid") not in devices:
      continue
    key = (e["pid"], e.get("tid"))
    if e["pid"] in with_op_line:
      if key not in op_lines:
        continue
    elif "stream" not in threads.get(key, "").lower():
      continue
    name = e.get("args", {}).get("hlo_op") or e["name"]
    if name.startswith("command_buffer"):
      name = e["name"]
    out.append(Op(name, float(e.get("ts", 0.0)), float(e.get("dur", 0.0)), key, e["name"]))
  return out


def idle(ops: list[Op]) -> dict:
  """The busiest device line's span (first op's start to last op's end),
  the time its ops ran and the time it stood idle between them, seconds,
  and its device-to-host copies (each one a point where the host waited
  for the device, e.g. a while loop's predicate)."""
  if not ops:
    return {"span_s": 0.0, "busy_s": 0.0, "idle_s": 0.0, "idle_share": 0.0, "host_copies": 0}
  lines: dict = {}
  for op in ops:
    lines.setdefault(op.line, []).append(op)
  line = max(lines.values(), key=lambda v: sum(o.dur for o in v))
  line.sort(key=lambda o: o.ts)
  span = line[-1].ts + line[-1].dur - line[0].ts
  busy = sum(o.dur for o in line)
  return {"span_s": span / 1e6, "busy_s": busy / 1e6, "idle_s": max(span - busy, 0.0) / 1e6,
          "idle_share": max(span - busy, 0.0) / span if span else 0.0,
          "host_copies": sum(1 for o in line if o.event == "MemcpyD2H")}


def _hlo_name(name: str, meta: dict) -> str:
  # a kernel is named as its fusion with '_N' for '.N' (loop_add_fusion_2 is loop_add_fusion.2)
  return name if name in meta else re.sub(r"_(\d+)$", r".\1", name)


def summarize(folder, hlo_text: str | None = None, wall_s: float | None = None) -> dict:
  """The parts' device time in a traced ``folder`` (see the module doc),
  the device's idle time (:func:`idle`) and the 25 costliest ops."""
  folder = pathlib.Path(folder)
  if hlo_text is None and (folder / "program.hlo.txt.gz").exists():
    with gzip.open(folder / "program.hlo.txt.gz", "rt") as f:
      hlo_text = f.read()
  meta = op_metadata(hlo_text or "")
  path = _trace_file(folder)
  ops = device_ops(path) if path else []
  parts, unmatched, by_op = {}, 0.0, {}
  for op in ops:
    key = _hlo_name(op.name, meta)
    if key not in meta:
      unmatched += op.dur
    part = part_of(*meta.get(key, ("", "")))
    parts[part] = parts.get(part, 0.0) + op.dur
    by_op[key] = by_op.get(key, 0.0) + op.dur
  total = sum(parts.values())
  top = sorted(by_op.items(), key=lambda kv: -kv[1])[:25]
  return {
      "trace": path, "wall_s": wall_s, "device_s": total / 1e6, "ops": len(ops),
      "unmatched_s": unmatched / 1e6, "idle": idle(ops),
      "parts": {k: {"s": v / 1e6, "share": v / total if total else 0.0}
                for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
      "top_ops": [{"op": k, "s": v / 1e6, "op_name": meta.get(k, ("", ""))[0][-160:],
                   "source": meta.get(k, ("", ""))[1].split("|")[0]} for k, v in top],
  }


def profile(fn: Callable[[], object], folder, hlo_text: str | None = None) -> dict:
  """Runs ``fn()`` (blocking on its result) under the JAX profiler, writes
  the trace and ``hlo_text`` into ``folder``, and returns :func:`summarize`'s
  summary with the traced call's wall time."""
  folder = pathlib.Path(folder)
  folder.mkdir(parents=True, exist_ok=True)
  if hlo_text is not None:
    with gzip.open(folder / "program.hlo.txt.gz", "wt", compresslevel=1) as f:  # 10 MB of text: fast, not small
      f.write(hlo_text)
  with jax.profiler.trace(str(folder), create_perfetto_trace=True):
    t = time.perf_counter()
    jax.block_until_ready(fn())
    wall = time.perf_counter() - t
  return summarize(folder, hlo_text, wall)


def format_summary(summary: dict) -> str:
  wall = "" if summary.get("wall_s") is None else f"traced call {summary['wall_s']:.3f} s wall, "
  lines = [f"{wall}device ops {summary['device_s']:.3f} s "
           f"({summary['ops']} ops; {summary['unmatched_s']:.3f} s without HLO metadata)"]
  i = summary.get("idle")
  if i and i["span_s"]:
    lines.append(f"  busiest device line: {i['span_s']:.3f} s from first op to last, {i['busy_s']:.3f} s busy, "
                 f"{i['idle_s']:.3f} s idle ({100 * i['idle_share']:.1f} %), {i['host_copies']} device-to-host copies")
  for part, v in summary["parts"].items():
    lines.append(f"  {part:52s} {v['s']:8.3f} s  {100 * v['share']:5.1f} %")
  if not summary["parts"]:
    lines.append("  (no device op events in the trace: a CPU trace, or the profiler found no device)")
  return "\n".join(lines)


def plot(summaries: dict, out) -> None:
  """Horizontal bars of each summary's parts (share of device time), one
  panel per summary: ``{title: summary}``."""
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  names = [p for p, _ in PARTS] + [OTHER]
  fig, axes = plt.subplots(1, len(summaries), figsize=(6.5 * len(summaries), 4.8), sharey=True, squeeze=False)
  for ax, (title, s) in zip(axes[0], summaries.items()):
    shares = [100 * s["parts"].get(n, {}).get("share", 0.0) for n in names]
    ax.barh(range(len(names)), shares, color=["#4c72b0" if n.startswith("physics") else "#dd8452" for n in names])
    for y, v in enumerate(shares):
      if v >= 0.05:
        ax.text(v + 0.5, y, f"{v:.1f} %", va="center", fontsize=8)
    i = s.get("idle") or {}
    ax.set_title(f"{title}\n{s['device_s']:.2f} s of device ops; idle {100 * i.get('idle_share', 0.0):.1f} % "
                 f"({i.get('host_copies', 0)} copies to the host)", fontsize=9)
    ax.set_xlabel("share of the device's op time (%)")
    ax.set_xlim(0, max(shares) * 1.2 + 1)
  axes[0][0].set_yticks(range(len(names)), names, fontsize=8)
  axes[0][0].invert_yaxis()
  fig.tight_layout()
  fig.savefig(out, dpi=110)
  plt.close(fig)


def main(argv=None) -> dict:
  """``python -m cassie_mjx.tools.profiling FOLDER [FOLDER ...] [--json F] [--plot F]``:
  the summary of traced folders (``bench --profile``'s, or any folder with a
  Perfetto trace and ``program.hlo.txt.gz``)."""
  import argparse  # pylint: disable=import-outside-toplevel
  ap = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
  ap.add_argument("folders", nargs="+")
  ap.add_argument("--json", default=None, help="write {folder: summary} here")
  ap.add_argument("--plot", default=None, help="draw the parts of each folder's device time into this PNG")
  args = ap.parse_args(argv)
  out = {}
  for folder in args.folders:
    if _trace_file(folder) is None:
      ap.error(f"{folder}: no Perfetto trace (perfetto_trace.json.gz) under it")
    out[folder] = summarize(folder)
    print(folder)
    print(format_summary(out[folder]))
  if args.json:
    with open(args.json, "w") as f:
      json.dump(out, f, indent=1)
  if args.plot:
    plot({pathlib.Path(k).name: v for k, v in out.items()}, args.plot)
    print(f"wrote {args.plot}")
  return out


if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  main()
