"""The smaller jobs: draw a course, plot learning curves, evaluate one policy, check a
model, and check that an env can serve a command before any work."""

from __future__ import annotations

import time
from typing import Mapping, Sequence

import jax
import numpy as np

from mjxnav import arena, dqn, envs, viz
from mjxnav import config as config_lib
from mjxnav.envs import base
from mjxnav.envs.base import MjxEnv
from mjxnav.errors import ConfigError, ModelError

# What a command may need of an env, and how to tell whether it has it.
NEEDS = {
    'discrete actions': lambda env: isinstance(env.num_actions, int),
    'physics': lambda env: isinstance(env, MjxEnv),
    'a camera': lambda env: getattr(env, 'renderer', None) is not None,
    'a course map': lambda env: env.course is not None,
}


def check_env(name: str, env_kwargs: Mapping | None = None, needs: str | Sequence[str] = (),
              env=None):
  """The env `name` (built with `env_kwargs`, unless `env` is given), after checking that
  it has what the command `needs` (keys of `NEEDS`); one-line ConfigError otherwise."""
  spec = envs.spec(name)  # an unknown name fails first, listing the known ones
  needs = [needs] if isinstance(needs, str) else list(needs)
  if not needs:
    return None
  env = env if env is not None else envs.make(name, **dict(env_kwargs or {}))
  for need in needs:
    if not NEEDS[need](env):
      raise ConfigError(f'env {name!r} ({spec.summary}) lacks {need}, which this command '
                        'needs; see `mjxnav envs`')
  return env


def render_course(env_name: str, env_kwargs: Mapping, out: str, views: int = 3, seed: int = 0,
                  with_mujoco: bool = True) -> str:
  """A course map with `views` camera frames along the path (and MuJoCo's own renderer
  beside each, `with_mujoco`) written to `out`; returns the path."""
  config_lib.check_out_file(out, config_lib.FIGURE_FORMATS)
  env = check_env(env_name, env_kwargs, 'a course map')
  course = env.course
  frames = []
  renderer = getattr(env, 'renderer', None)
  if isinstance(course, arena.Course):   # maze courses of cells (Turtlebot)
    cells = np.linspace(0, max(course.n - 2, 0), max(views, 1)).round().astype(int)
    poses = [(f'cell {k}', *course.start_pose(int(k))) for k in cells]
  else:                                # straight courses along x (hexapod): keep the yaw
    xs = np.linspace(course.start_x, course.goal_x, max(views, 1) + 1)[:-1]
    poses = [(f'x = {x:.2f} m', np.array([x, 0.0]), None) for x in xs]
  pose = (*poses[0][1], poses[0][2] or 0.0)
  if renderer is not None and views > 0:
    frames = _camera_frames(env, renderer, poses, seed, with_mujoco)
  fig = viz.course_figure(course, title=env_name, frames=frames, pose=pose)
  return viz.save_figure(fig, out)


def _camera_frames(env, renderer, poses, seed: int, with_mujoco: bool) -> list:
  render = jax.jit(renderer.render)
  make = jax.jit(env.make_data)
  qpos0 = np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(seed)).pipeline_state.qpos)
  camera = env.mj_model.camera(renderer.camera_id).name
  frames, gl_missing = [], False
  for label, xy, yaw in poses:
    qpos = qpos0.copy()
    qpos[:2] = xy
    if yaw is not None:
      qpos[3:7] = np.asarray(base.quat_mul(base.yaw_quat(np.float32(yaw)), np.asarray(env._quat0)))
    rgb, _ = render(make(np.asarray(qpos, np.float32)))
    frames.append((f'{label}: mjxnav', np.asarray(rgb)))
    if with_mujoco:
      ref = viz.mujoco_camera_image(env.mj_model, qpos, camera, rgb.shape[1], rgb.shape[0])
      if ref is not None:
        frames.append((f'{label}: mujoco.Renderer', ref))
      elif not gl_missing:
        gl_missing = True
        print('mujoco.Renderer is unavailable here (no OpenGL: install libosmesa6, or set '
              'MUJOCO_GL); drawing mjxnav\'s views only')
  return frames


def plot_curves(runs: Sequence[str], labels: Sequence[str], metrics: Sequence[str] | None,
                out: str) -> str:
  """Learning curves of training runs (their metrics.jsonl) written to `out`."""
  config_lib.check_out_file(out, config_lib.FIGURE_FORMATS)
  got = [(label, dqn.read_metrics(r)) for label, r in zip(labels, runs)]
  empty = [r for r, (_, rows) in zip(runs, got) if not rows]
  if empty:
    raise ConfigError(f'{", ".join(empty)}: metrics.jsonl holds no complete row yet '
                      '(training logs one per chunk of iterations)')
  metrics = list(metrics or viz.CURVE_METRICS)
  known = set().union(*(set(row) for _, rows in got for row in rows))
  missing = [m for m in metrics if m not in known]
  if missing:
    raise ConfigError(f'no run logged {", ".join(missing)}; keys in these runs: '
                      f'{", ".join(sorted(k for k in known if "/" in k))}')
  return viz.save_figure(viz.learning_curves(got, metrics), out)


def evaluate_policy(env_name: str, policy_dir: str, env_kwargs: Mapping | None = None,
                    episodes: int = 256, seed: int = 0) -> dict:
  """Greedy evaluation of a trained policy on a registered env (`dqn.evaluate_policy`)."""
  env = check_env(env_name, env_kwargs, 'discrete actions')
  return dqn.evaluate_policy(env, policy_dir, num_episodes=episodes, seed=seed)


def check_model(mjcf: str, steps: int = 100) -> str:
  """Can MJX load and simulate `mjcf`? One line saying so (ModelError naming why not)."""
  m = base.load_model(mjcf)
  try:
    mx = base.put_model(m)
  except ModelError as e:
    raise ModelError(f'{mjcf}: {e}') from None
  line = (f'{mjcf}: {m.nbody - 1} bodies, {m.ngeom} geoms, {m.nu} actuators, '
          f'timestep {m.opt.timestep:g} s; MJX can simulate it')
  if steps:
    t0 = time.perf_counter()
    bad = base.first_fault(mx, steps)
    if bad is not None:
      raise ModelError(f'{mjcf}: the MJX state blew up (non-finite, or |qvel| > '
                       f'{base.MAX_FINITE_QVEL:g}) at physics step {bad} of {steps} from '
                       'qpos0 with zero controls; lower the timestep or stiff gains')
    line += (f'; stays finite for {steps} steps from qpos0 with zero controls '
             f'({time.perf_counter() - t0:.1f} s)')
  return line
