"""Executes a notebook top to bottom and writes it back with its outputs.

    python examples/run_notebook.py                       # examples/quickstart.ipynb, in place
    python examples/run_notebook.py NB.ipynb --out X.ipynb --timeout 1200

The kernel is this Python interpreter (a kernelspec written to a temporary directory,
so no installed `python3` kernel of another environment is picked up), started in the
notebook's directory with the repository on `PYTHONPATH`, on the CPU unless
`JAX_PLATFORMS` says otherwise, and with JAX's persistent compilation cache in
`.jax_cache/` (the test suite's; `JAX_COMPILATION_CACHE_DIR` overrides) so that reruns
skip most compilation. `tests/test_notebook.py` calls `execute` the same way.

Needs the `test` extra (nbformat, nbclient, ipykernel).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NOTEBOOK = REPO / 'examples' / 'quickstart.ipynb'
KERNEL_NAME = 'mjxnav-notebook'


@contextlib.contextmanager
def _environ(**values):
  old = {k: os.environ.get(k) for k in values}
  os.environ.update({k: v for k, v in values.items() if v is not None})
  try:
    yield
  finally:
    for k, v in old.items():
      if v is None:
        os.environ.pop(k, None)
      else:
        os.environ[k] = v


def kernel_env(cache_dir: str | os.PathLike | None = None) -> dict[str, str]:
  """Environment variables for the kernel: repo on PYTHONPATH, CPU, compile cache."""
  path = os.environ.get('PYTHONPATH', '')
  return {
      'PYTHONPATH': os.pathsep.join([str(REPO)] + ([path] if path else [])),
      'JAX_PLATFORMS': os.environ.get('JAX_PLATFORMS', 'cpu'),
      'JAX_COMPILATION_CACHE_DIR': str(cache_dir or os.environ.get(
          'JAX_COMPILATION_CACHE_DIR', REPO / '.jax_cache')),
      'JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS': '1',
      'JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES': '0',
  }


def execute(path: str | os.PathLike = NOTEBOOK, out: str | os.PathLike | None = None,
            timeout: int = 900, cache_dir: str | os.PathLike | None = None):
  """Runs every cell of `path` in a fresh kernel; writes the executed notebook to `out`
  (None: nowhere) and returns it (an `nbformat.NotebookNode`).

  Raises `nbclient.exceptions.CellExecutionError` on the first failing cell
  (`timeout` seconds per cell).
  """
  import nbformat
  from ipykernel.kernelspec import install
  from jupyter_client.kernelspec import KernelSpecManager
  from jupyter_client.manager import KernelManager
  from nbclient import NotebookClient

  path = Path(path)
  nb = nbformat.read(path, as_version=4)
  with tempfile.TemporaryDirectory() as tmp, _environ(**kernel_env(cache_dir)):
    install(prefix=tmp, kernel_name=KERNEL_NAME)  # argv: this sys.executable
    ksm = KernelSpecManager(kernel_dirs=[str(Path(tmp) / 'share' / 'jupyter' / 'kernels')])
    km = KernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=ksm)
    client = NotebookClient(nb, km=km, timeout=timeout, kernel_name=KERNEL_NAME,
                            resources={'metadata': {'path': str(path.parent)}})
    client.execute()
  # Record the usual kernel name, not the temporary one.
  nb.metadata['kernelspec'] = {'display_name': 'Python 3', 'language': 'python',
                               'name': 'python3'}
  if out is not None:
    nbformat.write(nb, str(out))
  return nb


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('notebook', nargs='?', default=str(NOTEBOOK))
  p.add_argument('--out', help='where to write the executed notebook (default: in place)')
  p.add_argument('--timeout', type=int, default=900, help='seconds per cell')
  args = p.parse_args(argv)
  t0 = time.perf_counter()
  execute(args.notebook, args.out or args.notebook, args.timeout)
  print(f'executed {args.notebook} in {time.perf_counter() - t0:.0f} s -> '
        f'{args.out or args.notebook}')
  return 0


if __name__ == '__main__':
  sys.exit(main())
