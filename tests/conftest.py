"""Test configuration: CPU only, a persistent compilation cache, quiet MJX import."""

import os

os.environ.setdefault('JAX_PLATFORMS', 'cpu')
os.environ.setdefault('MUJOCO_GL', 'osmesa')
os.environ.setdefault('PYOPENGL_PLATFORM', 'osmesa')

import jax  # noqa: E402

_cache = os.path.join(os.path.dirname(os.path.dirname(__file__)), '.jax_cache')
jax.config.update('jax_compilation_cache_dir', _cache)
jax.config.update('jax_persistent_cache_min_compile_time_secs', 1.0)
jax.config.update('jax_persistent_cache_min_entry_size_bytes', 0)

import mjxnav._mjx  # noqa: E402,F401  (imports mujoco.mjx quietly)

import pytest  # noqa: E402


@pytest.fixture(scope='session')
def tiny():
  """The tiny straight Turtlebot course, LIDAR obs, with jitted reset/step (shared by
  test_turtlebot and the fault tests so it compiles once)."""
  import mjxnav
  env = mjxnav.make('turtlebot-tiny', obs='lidar', start_jitter_xy=0.0, start_jitter_yaw=0.0)
  return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope='session')
def reference_run(tmp_path_factory):
  """The tiny CLI run of `reliability_common` (a real subprocess), uninterrupted:
  (out_dir, seconds it took, its stdout)."""
  import time
  import reliability_common as rc
  out = tmp_path_factory.mktemp('reference')
  t0 = time.perf_counter()
  res = rc.cli(['train', *rc.ARGS, '--out', out])
  assert res.returncode == 0, res.stdout + res.stderr
  return out, time.perf_counter() - t0, res.stdout


# The slowest files first. `make test` runs two workers that take a file at a time
# (--dist loadfile) in collection order: a slow file taken last runs alone at the end
# while the other worker idles.
SLOW_FIRST = ('test_reproduce.py', 'test_reliability_interrupt_envs.py', 'test_notebook.py',
              'test_reliability_interrupt.py', 'test_demo.py', 'test_brax_ppo.py')


def pytest_collection_modifyitems(items):
  rank = {name: i for i, name in enumerate(SLOW_FIRST)}
  items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))  # stable
