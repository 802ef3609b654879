"""Measures the hexapod's two CPG gaits and a hand-made switcher.

  python -m experiments.hexapod_gaits [--out runs/hexapod_gaits]

Prints a table (flat-ground speed, foot clearance, obstacle crossing and goal times
on the terrain course) and writes PNGs to --out: foot height vs time on flat ground,
progress vs time on the terrain course, and (with MuJoCo's OpenGL renderer, e.g.
MUJOCO_GL=osmesa) side snapshots of the robot on the course.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault('JAX_PLATFORMS', 'cpu')

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import mjxnav  # noqa: E402
from mjxnav.envs import hexapod  # noqa: E402

GAIT_NAMES = ('fast', 'high')  # gait 0 = pi1, gait 1 = pi2


def flat_run(seconds: float):
  env = mjxnav.make('hexapod-flat', obs='proprio', reset_noise=0.0)
  n = int(round(seconds / env.dt))
  fn = jax.jit(lambda plans: hexapod.gait_rollout(env, lambda p, t, s: p, plans, n))
  t0 = time.perf_counter()
  compiled = fn.lower(jnp.array([0, 1])).compile()
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  _, trace = jax.block_until_ready(compiled(jnp.array([0, 1])))
  run_s = time.perf_counter() - t0
  return env, jax.tree.map(np.asarray, trace), compile_s, 2 * n / run_s


def terrain_run(seconds: float):
  env = mjxnav.make('hexapod-terrain', obs='proprio', reset_noise=0.0)
  n = int(round(seconds / env.dt))
  plans = jnp.array([[0, 0], [1, 1], [0, 1]])  # gait in region (flat, obstacle)

  def choose(plan, t, state):
    return plan[jnp.clip(state.info['region'], 0, 1)]

  fn = jax.jit(lambda plans: hexapod.gait_rollout(env, choose, plans, n))
  t0 = time.perf_counter()
  compiled = fn.lower(plans).compile()
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  _, trace = jax.block_until_ready(compiled(plans))
  run_s = time.perf_counter() - t0
  return env, jax.tree.map(np.asarray, trace), compile_s, 3 * n / run_s


def first_time(flags, dt):
  hits = np.nonzero(flags)[0]
  return float(hits[0] * dt) if hits.size else float('nan')


def snapshots(env, trace, names, times, path):
  """Side views of each strategy's robot at `times` (s), tiled into one PNG."""
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  from mjxnav._mjx import mujoco  # pylint: disable=import-outside-toplevel
  m = env.mj_model
  d = mujoco.MjData(m)
  cam = mujoco.MjvCamera()
  cam.type = mujoco.mjtCamera.mjCAMERA_FREE
  cam.distance, cam.azimuth, cam.elevation = 1.1, 90.0, -15.0
  fig, axes = plt.subplots(len(names), len(times), figsize=(3 * len(times), 2.4 * len(names)))
  with mujoco.Renderer(m, height=240, width=320) as renderer:
    for i, name in enumerate(names):
      for j, t in enumerate(times):
        k = min(int(round(t / env.dt)), trace['qpos'].shape[1] - 1)
        d.qpos[:] = trace['qpos'][i, k]
        mujoco.mj_forward(m, d)
        cam.lookat[:] = [d.qpos[0], 0.0, 0.1]
        renderer.update_scene(d, cam)
        ax = axes[i, j]
        ax.imshow(renderer.render())
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f'{name}, t = {t:.0f} s, x = {d.qpos[0]:.2f} m', fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def camera_views(env, trace, index, times, path):
  """The torso camera `head` at `times` (s), 64x48: top row mujoco.Renderer (OpenGL),
  bottom row the env's 'rgb' observation (mjxnav.renderer, what the meta-policy sees)."""
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  from mjxnav._mjx import mujoco, mjx  # pylint: disable=import-outside-toplevel
  rgb_env = mjxnav.make('hexapod-terrain', obs='rgb')
  render = jax.jit(lambda dx: rgb_env.renderer.render(dx)[0])
  m = env.mj_model
  d = mujoco.MjData(m)
  fig, axes = plt.subplots(2, len(times), figsize=(2.6 * len(times), 4.4))
  with mujoco.Renderer(m, height=env.config.height, width=env.config.width) as renderer:
    for j, t in enumerate(times):
      k = min(int(round(t / env.dt)), trace['qpos'].shape[1] - 1)
      d.qpos[:] = trace['qpos'][index, k]
      mujoco.mj_forward(m, d)
      renderer.update_scene(d, 'head')
      axes[0, j].imshow(renderer.render())
      axes[1, j].imshow(np.asarray(render(mjx.put_data(m, d))))
      axes[0, j].set_title(f't = {t:.0f} s, x = {d.qpos[0]:.2f} m', fontsize=8)
  axes[0, 0].set_ylabel('mujoco.Renderer', fontsize=8)
  axes[1, 0].set_ylabel("env obs 'rgb'", fontsize=8)
  for ax in axes.flat:
    ax.set_xticks([])
    ax.set_yticks([])
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument('--out', default='runs/hexapod_gaits')
  parser.add_argument('--flat-seconds', type=float, default=10.0)
  parser.add_argument('--terrain-seconds', type=float, default=16.0)
  parser.add_argument('--no-snapshots', action='store_true')
  args = parser.parse_args(argv)
  os.makedirs(args.out, exist_ok=True)
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel

  fenv, ftr, fcomp, fsps = flat_run(args.flat_seconds)
  tenv, ttr, tcomp, tsps = terrain_run(args.terrain_seconds)
  dt = fenv.dt
  steady = slice(int(3 / dt), int(min(9, args.flat_seconds) / dt))
  x = ftr['xy'][:, :, 0]
  speed = (x[:, steady.stop - 1] - x[:, steady.start]) / ((steady.stop - 1 - steady.start) * dt)
  clearance = ftr['foot_height'][:, steady].max(axis=1)  # (gait, leg)

  course = tenv.course
  x0, length, height = course.obstacle
  names = ('fast', 'high', 'switcher')
  tx = ttr['xy'][:, :, 0]
  # Crossing time: from the torso at 0.3 m before the block's face until the torso is
  # 0.2 m past its back edge (all legs off the block).
  t_enter = [first_time(tx[i] >= x0 - 0.3, dt) for i in range(3)]
  t_leave = [first_time(tx[i] >= x0 + length + 0.2, dt) for i in range(3)]
  t_goal = [first_time(ttr['success'][i] > 0, dt) for i in range(3)]
  falls = ttr['collision'].sum(axis=1)

  print(f'\nFlat ground ({args.flat_seconds:.0f} s; speed over t = 3-9 s):')
  print(f'{"gait":<8} {"speed m/s":>10} {"clearance m (min-max over legs)":>34} {"falls":>6}')
  for g, name in enumerate(GAIT_NAMES):
    print(f'{name:<8} {speed[g]:>10.3f} {clearance[g].min():>20.3f} - {clearance[g].max():.3f}'
          f' {int(ftr["collision"][g].sum()):>10}')
  print(f'speed ratio fast/high: {speed[0] / speed[1]:.2f}')
  print(f'\nTerrain course (block {height:.2f} m high at x = {x0:.1f}-{x0 + length:.1f} m, '
        f'goal x = {course.goal_x:.1f} m, {args.terrain_seconds:.0f} s):')
  print(f'{"policy":<9} {"cross s":>8} {"goal s":>8} {"max x m":>8} {"progress":>9} '
        f'{"falls":>6}')
  progress = np.asarray(course.progress(jnp.asarray(ttr['xy']))).max(axis=1)
  for i, name in enumerate(names):
    cross = t_leave[i] - t_enter[i]
    print(f'{name:<9} {cross:>8.2f} {t_goal[i]:>8.2f} {tx[i].max():>8.2f} '
          f'{progress[i]:>9.2f} {int(falls[i]):>6}')
  print(f'(cross: torso from {x0 - 0.3:.1f} m to {x0 + length + 0.2:.1f} m; nan: never.)')
  print(f'\nCPU: flat {fsps:.0f} env steps/s (2 envs), terrain {tsps:.0f} env steps/s '
        f'(3 envs); compile {fcomp:.1f} s (flat), {tcomp:.1f} s (terrain); '
        f'{jax.device_count()} {jax.devices()[0].platform} device(s), {os.cpu_count()} cores')

  t = np.arange(ftr['xy'].shape[1]) * dt
  fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
  window = (t >= 4) & (t <= 7)
  for g, ax in enumerate(axes):
    for leg in (0, 1):
      ax.plot(t[window], ftr['foot_height'][g, window, leg], label=f'leg {leg + 1}')
    ax.axhline(tenv.config.obstacle_height, color='r', ls='--', lw=1, label='obstacle height')
    ax.set_ylabel('foot height (m)')
    ax.set_title(f'{GAIT_NAMES[g]} gait on flat ground (legs 1 and 2: tripods A and B)')
    ax.legend(loc='upper right', fontsize=8)
  axes[-1].set_xlabel('time (s)')
  fig.tight_layout()
  fig.savefig(os.path.join(args.out, 'foot_height.png'), dpi=100)
  plt.close(fig)

  t = np.arange(ttr['xy'].shape[1]) * dt
  fig, ax = plt.subplots(figsize=(8, 4))
  for i, name in enumerate(names):
    ax.plot(t, np.clip(tx[i] / course.goal_x, 0, None), label=name)
  lo, hi = course.zone
  ax.axhspan(x0 / course.goal_x, (x0 + length) / course.goal_x, color='r', alpha=0.15,
             label='block')
  ax.axhspan(lo / course.goal_x, hi / course.goal_x, color='orange', alpha=0.1,
             label="region 'obstacle'")
  ax.axhline(1.0, color='k', lw=1)
  ax.set_xlabel('time (s)')
  ax.set_ylabel('torso x / goal x')
  ax.set_title('terrain course: progress')
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(os.path.join(args.out, 'progress.png'), dpi=100)
  plt.close(fig)

  if not args.no_snapshots:
    try:
      snapshots(tenv, ttr, names, (2.0, 4.0, 6.0, 9.0),
                os.path.join(args.out, 'snapshots.png'))
      camera_views(tenv, ttr, 1, (0.0, 3.0, 5.0, 6.0, 8.0),
                   os.path.join(args.out, 'head_camera.png'))
    except Exception as e:  # pylint: disable=broad-except  (no OpenGL: skip the picture)
      print(f'snapshots skipped: {e}')
  print(f'plots in {args.out}/')


if __name__ == '__main__':
  main()
