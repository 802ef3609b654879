"""The layers of docs/ARCHITECTURE.md, read off the source: no module imports a layer
above its own, there is no import cycle, imports sit at module top (but for the
exceptions the doc names), and nothing probes an env with `hasattr` for baselines."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / 'mjxnav'

# Layer of each top-level module or package of mjxnav (docs/ARCHITECTURE.md), lowest
# first; the utilities beside the layers are layer 0, usable by all.
LAYERS = {
    'errors': 0, 'config': 0, 'distributed': 0, '_mjx': 0,
    'arena': 1, 'renderer': 1, 'envs': 1, 'cpg': 1, 'viz': 1,
    'dqn': 2,
    'hier': 3,
    'baselines': 4,
    'evaluation': 5,
    'app': 6,
    'cli': 7, 'cli_reference': 7, '__main__': 7,
}
# Imports inside functions, each with the reason docs/ARCHITECTURE.md gives.
LATE_IMPORTS = {
    # The CLI imports what a command needs once it runs: --help stays ~0.1 s.
    ('cli', 'mjxnav.app'), ('cli', 'mjxnav.app.bench'), ('cli', 'mjxnav.app.demo'),
    ('cli', 'mjxnav.app.reproduce'), ('cli', 'mjxnav.dqn'), ('cli', 'mjxnav.dqn.runner'),
    ('cli', 'mjxnav.envs'), ('cli', 'mjxnav.evaluation'), ('cli', 'mjxnav.distributed'),
    ('cli', 'mjxnav.hier'),
    ('cli_reference', 'mjxnav.cli'),     # the CLI imports its reference generator's module
    # matplotlib, imageio and MuJoCo's GL renderer on first drawing.
    ('viz', 'matplotlib'), ('viz', 'matplotlib.pyplot'), ('viz', 'mujoco'),
    ('viz', 'imageio.v2'), ('viz', 'matplotlib.patches'), ('arena', 'matplotlib.patches'),
    ('envs.dynamic', 'matplotlib.patches'), ('envs.hexapod', 'matplotlib.patches'),
    # `import mjxnav` stays fast: it sets XLA and GL flags before anything else.
    ('__init__', 'mjxnav.envs'), ('__init__', 'importlib.util'), ('__init__', 'sys'),
    ('__init__', 'ctypes.util'),
    ('dqn.runner', 'mjxnav.envs'),       # the registry, only for an env given by name
}


def _modules():
  for path in sorted(PKG.rglob('*.py')):
    rel = path.relative_to(PKG).with_suffix('')
    parts = [p for p in rel.parts if p != '__init__'] or ['__init__']
    yield '.'.join(parts), path


def _imports(path):
  """(module imported, is it at module top) for every import statement of `path`:
  `from a.b import c` imports a.b.c where that is a module of ours, else a.b; an
  import inside a function or class is not at the top (one in a module-level `with`,
  `try` or `if` is)."""
  tree = ast.parse(path.read_text())
  inner = set()
  for node in ast.walk(tree):
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
      inner.update(id(n) for n in ast.walk(node) if n is not node)
  ours = {f'mjxnav.{m}' for m, _ in _modules()}
  for node in ast.walk(tree):
    if isinstance(node, ast.Import):
      names = [a.name for a in node.names]
    elif isinstance(node, ast.ImportFrom) and node.module:
      subs = [f'{node.module}.{a.name}' for a in node.names]
      names = [n for n in subs if n in ours] or [node.module]
    else:
      continue
    for name in names:
      yield name, id(node) not in inner


def _layer(name: str) -> int | None:
  parts = name.split('.')
  if parts[0] != 'mjxnav':
    return None
  return LAYERS[parts[1]] if len(parts) > 1 else None


def test_no_module_imports_a_layer_above_its_own():
  upward = []
  for mod, path in _modules():
    own = LAYERS.get(mod.split('.')[0]) if mod != '__init__' else 0
    for name, _ in _imports(path):
      theirs = _layer(name)
      if own and theirs is not None and theirs > own:
        upward.append(f'{mod} (layer {own}) imports {name} (layer {theirs})')
      if own == 0 and theirs and mod not in ('__init__',):
        upward.append(f'{mod} (a utility) imports {name}')
  assert not upward, upward


def test_no_import_cycle():
  graph = {}
  for mod, path in _modules():
    graph[mod] = {n.removeprefix('mjxnav.') for n, top in _imports(path)
                  if n.startswith('mjxnav.') and top}
  known = set(graph)
  graph = {m: {d for d in deps if d in known and d != m} for m, deps in graph.items()}
  seen, stack, cycles = set(), [], []

  def visit(m):
    if m in stack:
      cycles.append(stack[stack.index(m):] + [m])
      return
    if m in seen:
      return
    seen.add(m)
    stack.append(m)
    for d in graph[m]:
      visit(d)
    stack.pop()

  for m in graph:
    visit(m)
  assert not cycles, cycles


def test_imports_sit_at_module_top():
  late = sorted({(mod, name) for mod, path in _modules() for name, top in _imports(path)
                 if not top} - LATE_IMPORTS)
  assert not late, late


def test_nothing_probes_for_baselines_with_hasattr():
  words = ('selector', 'named_policies', 'handcrafted', 'use_layout', 'observation')
  found = []
  for mod, path in _modules():
    for node in ast.walk(ast.parse(path.read_text())):
      if (isinstance(node, ast.Call) and getattr(node.func, 'id', None) in ('hasattr', 'getattr')
          and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
          and any(w in str(node.args[1].value) for w in words)):
        found.append(f'{mod}:{node.lineno} {node.func.id}(..., {node.args[1].value!r})')
  assert not found, found
