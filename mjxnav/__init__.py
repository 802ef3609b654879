"""mjxnav: learn and sequence robot behaviours for visual navigation on the accelerator.

    import mjxnav
    env = mjxnav.make('turtlebot-env1')          # a brax-style MJX env
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))

Submodules: `arena` (courses), `renderer` (JAX raycast camera and LIDAR), `cpg`
(hexapod gaits), `dqn` (double dueling DQN), `hier` (meta-policies), `envs`.
"""

import os as _os

__version__ = '0.1.0'

# jaxlib's CPU runtime can deadlock on MJX's batched Cholesky (the hexapod's contacts) at
# >= 48 envs on few cores (docs/HEXAPOD.md); its older scheduler does not. XLA reads the
# flag when JAX first starts a backend, so setting it here covers `import jax, mjxnav`
# too. Skipped where a GPU/TPU plugin is installed (a flag another jaxlib lacks would be
# fatal there); MJXNAV_KEEP_XLA_FLAGS=1 leaves XLA_FLAGS alone.
_FLAG = '--xla_cpu_enable_concurrency_optimized_scheduler'


def _accelerator_plugin() -> bool:
  import importlib.util
  return any(importlib.util.find_spec(m) is not None for m in (
      'jax_cuda12_plugin', 'jax_cuda13_plugin', 'jax_rocm60_plugin', 'libtpu'))


if (_FLAG not in _os.environ.get('XLA_FLAGS', '') and not _os.environ.get('MJXNAV_KEEP_XLA_FLAGS')
    and not _accelerator_plugin()):
  _os.environ['XLA_FLAGS'] = (_os.environ.get('XLA_FLAGS', '') + f' {_FLAG}=false').strip()


# mujoco picks its OpenGL backend when first imported, GLFW by default, and GLFW aborts
# the whole process (no exception) where there is no display. So on a headless Linux
# machine, and only while MUJOCO_GL is unset, use OSMesa or EGL where installed, else
# none: the views that compare with `mujoco.Renderer` are then skipped, not fatal.
def _headless_gl_backend() -> str | None:
  import sys
  if (_os.environ.get('MUJOCO_GL') or not sys.platform.startswith('linux')
      or _os.environ.get('DISPLAY') or _os.environ.get('WAYLAND_DISPLAY')):
    return None
  import ctypes.util
  for backend, lib in (('osmesa', 'OSMesa'), ('egl', 'EGL')):
    if ctypes.util.find_library(lib):
      return backend
  return 'disable'


_GL = _headless_gl_backend()
if _GL:
  _os.environ['MUJOCO_GL'] = _GL


def make(name: str, **overrides):
  """Builds a registered env (see `mjxnav envs` for the names)."""
  from mjxnav import envs
  return envs.make(name, **overrides)


def registered_envs():
  from mjxnav import envs
  return envs.registered_envs()
