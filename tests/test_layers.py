"""The package's folders are layers that depend one way only.

base (``cassie_mjx``'s own modules: configs as data, the workarounds, the
compilation cache, the shipped policies, the frozen policy format) <- sim
(``cassie_mjx/sim``: the robot and its world) <- tasks (``cassie_mjx/tasks``:
the registry, the envs, each task's evaluation) <- learning
(``cassie_mjx/learning``: PPO, training runs, curricula, cloning) <- tools
(``cassie_mjx/tools``: the commands). A module imports its own layer or the
ones below it, the imports between the package's modules form no cycle, and
every import of the package's own modules is a statement of the module
itself, at its top, where a reader sees what the module depends on (none
inside a function or the ``__main__`` block), except those in
:data:`DEFERRED`.

The modules are read with ``ast``, not imported, so that the imports inside
functions count too.
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "cassie_mjx"

# Lowest first; a module may import modules of its own layer and the
# layers before it. The base layer is the package's top-level modules, named
# one by one (a new one is placed on purpose); every other layer is a folder
# of the package, with all the modules and packages inside it.
BASE = ("cassie_mjx", "cassie_mjx.config", "cassie_mjx.compat", "cassie_mjx.cache", "cassie_mjx.shipped",
        "cassie_mjx.policy")
FOLDERS = ("sim", "tasks", "learning", "tools")
NAMES = ["base", *FOLDERS]


# Imports of the package's own modules below the top of a module (inside
# a function, say): (importer, imported) -> why. Only for a module whose import needs a heavy optional
# dependency (OpenGL, matplotlib, torch) that the importer's other uses do
# without. None does: render, curves and convert_torch import theirs
# inside their own functions, so importing them costs nothing.
DEFERRED: dict[tuple[str, str], str] = {}


def _modules() -> dict[str, pathlib.Path]:
  """Every module of the package: dotted name -> file."""
  out = {}
  for path in sorted(PACKAGE.rglob("*.py")):
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[-1] == "__init__":
      parts = parts[:-1]
    out[".".join(parts)] = path
  return out


MODULES = _modules()


def _is_package(name: str) -> bool:
  return MODULES[name].name == "__init__.py"


def _targets(importer: str, node: ast.Import | ast.ImportFrom) -> set[str]:
  """The package's modules that running ``node`` in module ``importer``
  imports: the named module, the named submodules of a ``from`` import,
  and the packages above them that ``importer`` is not inside (Python
  runs a package's ``__init__`` before its submodules)."""
  if isinstance(node, ast.Import):
    named = [alias.name for alias in node.names]
  else:
    base = node.module or ""
    if node.level:
      package = importer if _is_package(importer) else importer.rpartition(".")[0]
      for _ in range(node.level - 1):
        package = package.rpartition(".")[0]
      base = f"{package}.{base}" if base else package
    named = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
  out = set()
  for name in named:
    if name.split(".")[0] != "cassie_mjx":
      continue
    parts = name.split(".")
    for i in range(1, len(parts) + 1):
      above = ".".join(parts[:i])
      if above in MODULES and above != importer and not importer.startswith(above + "."):
        out.add(above)
  return out


def _imports_of(importer: str, source: str) -> list[tuple[str, str, int, bool]]:
  """(importer, imported, line, below the top) for each import of the
  package's own modules in ``source``, the text of module ``importer``;
  below the top: inside a function, a class, or an ``if``, ``try`` or
  ``with`` block (the ``__main__`` block too), not a statement of the
  module itself."""
  found = []
  tree = ast.parse(source)
  for node in ast.walk(tree):
    if isinstance(node, (ast.Import, ast.ImportFrom)):
      for target in sorted(_targets(importer, node)):
        found.append((importer, target, node.lineno, node not in tree.body))
  return found


def _layer(module: str) -> int | None:
  """The index in :data:`NAMES` of ``module``'s layer: 0 for a module of
  :data:`BASE`, else its folder's; None for a top-level module that
  :data:`BASE` does not name."""
  if module in BASE:
    return 0
  parts = module.split(".")
  if len(parts) > 1 and parts[1] in FOLDERS and (len(parts) > 2 or _is_package(module)):
    return 1 + FOLDERS.index(parts[1])
  return None


IMPORTS = [i for m, path in MODULES.items() for i in _imports_of(m, path.read_text())]
LAYER_OF = {m: layer for m in MODULES if (layer := _layer(m)) is not None}


def _where(importer: str, line: int) -> str:
  return f"{MODULES[importer].relative_to(ROOT)}:{line}"


def test_every_module_has_one_layer():
  unplaced = sorted(set(MODULES) - set(LAYER_OF))
  assert not unplaced, (f"put these modules into a layer's folder ({', '.join(FOLDERS)}) or, for the base, "
                        f"into BASE: {unplaced}")
  unknown = sorted(set(BASE) - set(MODULES)) + [f for f in FOLDERS if f"cassie_mjx.{f}" not in MODULES]
  assert not unknown, f"BASE or FOLDERS names modules or folders that do not exist: {unknown}"


def test_imports_go_down_the_layers():
  upward = [f"{_where(a, line)}: {a} ({NAMES[LAYER_OF[a]]}) imports {b} ({NAMES[LAYER_OF[b]]})"
            for a, b, line, _ in IMPORTS if a in LAYER_OF and b in LAYER_OF and LAYER_OF[b] > LAYER_OF[a]]
  assert not upward, "imports of a higher layer:\n" + "\n".join(upward)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
  """The strongly connected components of more than one module (Tarjan),
  and the modules that import themselves."""
  index, low, stack, on_stack, out = {}, {}, [], set(), []

  def connect(v):
    index[v] = low[v] = len(index)
    stack.append(v)
    on_stack.add(v)
    for w in sorted(edges.get(v, ())):
      if w not in index:
        connect(w)
        low[v] = min(low[v], low[w])
      elif w in on_stack:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      component = []
      while True:
        w = stack.pop()
        on_stack.discard(w)
        component.append(w)
        if w == v:
          break
      if len(component) > 1 or v in edges.get(v, ()):
        out.append(sorted(component))

  for v in sorted(edges):
    if v not in index:
      connect(v)
  return out


def test_no_import_cycles():
  edges: dict[str, set[str]] = {}
  for a, b, _, _ in IMPORTS:
    edges.setdefault(a, set()).add(b)
  cycles = _cycles(edges)
  assert not cycles, "modules that import each other (directly or through others): " + "; ".join(
      " <-> ".join(c) for c in cycles)


def test_own_modules_are_imported_at_the_top():
  inside = [(a, b, line) for a, b, line, below in IMPORTS if below]
  hidden = [f"{_where(a, line)}: {a} imports {b} below the top of the module" for a, b, line in sorted(inside)
            if (a, b) not in DEFERRED]
  assert not hidden, ("import these at the top of the module (or, to defer a heavy optional dependency, "
                      "add them to DEFERRED with the reason):\n" + "\n".join(hidden))
  stale = sorted(set(DEFERRED) - {(a, b) for a, b, _ in inside})
  assert not stale, f"DEFERRED lists imports that are not below the top of a module: {stale}"


def test_the_reader_finds_every_kind_of_import():
  """What the checks above rest on: plain, ``from`` and relative imports,
  imports below the top (the ``__main__`` block, functions, methods), and
  the package whose ``__init__`` an import of its submodule runs (not for
  a module inside it)."""
  source = """
import numpy
import cassie_mjx.sim.scene
from cassie_mjx import config as cfgmod, tasks
from cassie_mjx.tasks import base
from . import scripted
if __name__ == "__main__":
  from cassie_mjx import cache
def f():
  from cassie_mjx import policy
class C:
  def g(self):
    import cassie_mjx.sim.robot
"""
  got = {(b, line, f) for _, b, line, f in _imports_of("cassie_mjx.tasks.dodge.env", source)}
  assert got == {("cassie_mjx.sim", 3, False), ("cassie_mjx.sim.scene", 3, False), ("cassie_mjx.config", 4, False),
                 ("cassie_mjx.tasks.base", 5, False), ("cassie_mjx.tasks.dodge.scripted", 6, False),
                 ("cassie_mjx.cache", 8, True), ("cassie_mjx.policy", 10, True), ("cassie_mjx.sim", 13, True),
                 ("cassie_mjx.sim.robot", 13, True)}
  # From outside cassie_mjx.tasks, importing one of its modules runs the __init__.py of each package above it.
  got = {b for _, b, _, _ in _imports_of("cassie_mjx.learning.run", "from cassie_mjx.tasks.dodge import env\n")}
  assert got == {"cassie_mjx.tasks", "cassie_mjx.tasks.dodge", "cassie_mjx.tasks.dodge.env"}


def test_the_layers_are_the_folders():
  """What the layer of a module rests on: the base by name, the rest by folder."""
  assert [_layer(m) for m in ("cassie_mjx", "cassie_mjx.policy", "cassie_mjx.sim", "cassie_mjx.sim.scene",
                              "cassie_mjx.tasks.dodge.evaluate", "cassie_mjx.learning.run",
                              "cassie_mjx.tools.bench")] == [0, 0, 1, 1, 2, 3, 4]
