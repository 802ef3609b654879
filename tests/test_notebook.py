"""examples/quickstart.ipynb: its saved outputs, and a fresh run top to bottom.

The slow test executes the notebook in a kernel of this interpreter (as
`examples/run_notebook.py` does, with the suite's compilation cache) and checks that it
ran without errors, that its figures came out and that what its text says still holds.
"""

import importlib.util
import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip('nbformat')
pytest.importorskip('nbclient')
pytest.importorskip('ipykernel')

REPO = Path(__file__).resolve().parent.parent
NOTEBOOK = REPO / 'examples' / 'quickstart.ipynb'


def _runner():
  spec = importlib.util.spec_from_file_location('run_notebook',
                                                REPO / 'examples' / 'run_notebook.py')
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


def _code_cells(nb):
  return [c for c in nb.cells if c.cell_type == 'code']


def _text(cell):
  return ''.join(o.get('text', '') for o in cell.outputs if o.output_type == 'stream')


def _images(cell):
  return [o for o in cell.outputs
          if o.output_type in ('display_data', 'execute_result') and 'image/png' in o.data]


def _cell(nb, needle):
  cells = [c for c in _code_cells(nb) if needle in c.source]
  assert len(cells) == 1, f'expected one code cell with {needle!r}'
  return cells[0]


def _check_outputs(nb):
  """What the notebook must show, whether saved or freshly run."""
  for c in _code_cells(nb):
    assert not [o for o in c.outputs if o.output_type == 'error'], c.source[:80]
    assert c.outputs, f'a code cell without output: {c.source[:80]!r}'
    # Every figure shown comes out as a PNG.
    shown = len(re.findall(r'(?<!def )\bshow\(', c.source))
    assert len(_images(c)) == shown, c.source[:80]
  assert _images(_cell(nb, 'viz.activation_map'))
  assert _images(_cell(nb, 'viz.course_figure'))
  hexa = _text(_cell(nb, 'gait_rollout'))
  assert re.search(r'fast only .* goal not reached', hexa), hexa
  assert re.search(r'switcher.* goal at \d', hexa), hexa
  for learner, needle in (('dqn', 'train_low'), ('pqn', "algorithm='pqn'")):
    text = _text(_cell(nb, needle))
    m = re.search(rf'{learner} \(.*\), greedy, 256 episodes: success \d+% -> (\d+)%', text)
    assert m and int(m.group(1)) >= 90, f'the tiny {learner} should learn the pixel probe'
  meta = _text(_cell(nb, 'hier.MetaEnv'))
  assert 'duration 10' in meta and 'xy' in meta
  table = _text(_cell(nb, 'make_evaluator'))
  assert '| hand-crafted (region' in table and '| hand-crafted (by sight)' in table


def test_saved_notebook_is_valid_and_has_its_outputs():
  nb = nbformat.read(NOTEBOOK, as_version=4)
  nbformat.validate(nb)
  _check_outputs(nb)
  counts = [c.execution_count for c in _code_cells(nb)]
  assert counts == list(range(1, len(counts) + 1)), 'save it executed top to bottom'


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tmp_path):
  out = tmp_path / 'quickstart.ipynb'
  nb = _runner().execute(NOTEBOOK, out, timeout=900, cache_dir=REPO / '.jax_cache')
  _check_outputs(nb)
  assert out.exists()
