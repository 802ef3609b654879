"""What people would rather look at than read: activation maps, where episodes end,
episode videos (camera or LIDAR), and the layout and N sweeps' plots."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import viz
from mjxnav.evaluation.build import build, rebuild_meta_env
from mjxnav.evaluation.rows import HANDCRAFTED, HANDCRAFTED_AHEAD, HANDCRAFTED_SIGHT, LEARNED, N_FREE
from mjxnav.renderer import lidar_angles


def write_episode_ends(course, results, names, path, decorate=None):
  ends = [(title, r.end_xy, r.end_progress, r.success, r.end_active, r.collision)
          for title, r in results.items()]
  fig = viz.episode_ends(course, ends, names, decorate=decorate)
  return viz.save_figure(fig, str(path))


def write_activation_maps(meta, results, names, path):
  course = meta.env.course
  if course is None:
    return None
  paths = []
  for title in (LEARNED, HANDCRAFTED, HANDCRAFTED_AHEAD, HANDCRAFTED_SIGHT):
    if title in results:
      r = results[title]
      paths.append((title, r.trace_xy[0], r.trace_active[0]))
  if not paths:
    return None
  fig = viz.activation_map(course, paths, names, decorate=meta.env.draw_scene)
  return viz.save_figure(fig, str(path))


def _video_info(env) -> tuple[str, ...]:
  """Low-level info keys the video draws: for a LIDAR env those it has; none for a
  camera."""
  if getattr(getattr(env, 'config', None), 'obs', None) != 'lidar':
    return ()
  spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  return ('xy',) + tuple(k for k in ('yaw', 'obstacle_xy') if k in spec.info)


def write_episode_video(env_name, low, n_steps, meta_dir, path, env_kwargs=None, seed=0,
                        every: int = 2, episodes: int = 1, max_meta_steps: int | None = None,
                        built=None):
  """One episode of the learned meta-policy: top-down view with the active policy
  annotated, and beside it the camera image or, for a LIDAR env, the scan (a polar
  plot, and its returns drawn on the map; moving obstacles where they are). MP4 (or
  GIF without ffmpeg). It is the first of the table's `episodes` episodes from `seed`
  (its keys, as `make_evaluator` gives them; alone, not in a batch, its physics
  may round apart late in the episode), of at most `max_meta_steps` meta-steps.
  `built`: the table's `build` result (meta-env, selectors, names), whose loaded
  policies it reuses instead of reading them again."""
  table_meta, selectors, names = built or build(env_name, low, n_steps, meta_dir, None,
                                                env_kwargs)
  meta = rebuild_meta_env(table_meta, {}, trace_obs=True,
                          trace_info=_video_info(table_meta.env))
  lidar = bool(meta.trace_info)  # (only a LIDAR video traces info)
  select = selectors[LEARNED]
  steps = int(max_meta_steps or meta.episode_length)

  @jax.jit
  def rollout(key):
    k_reset, k_run = jax.random.split(key)
    state = meta.reset(k_reset)

    def body(carry, k):
      state, done = carry
      k_sel, k_step = jax.random.split(k)
      a = select(state.obs, state.info, k_sel)
      nxt = meta.step(state.replace(info={**state.info, 'rng': k_step}), a)
      tr = nxt.info['trace']
      alive = (1.0 - done) * tr['alive']
      out = (tr['xy'], tr['obs'], alive, jnp.broadcast_to(a, alive.shape), tr.get('info', {}))
      state2 = jax.tree.map(lambda n, o: jnp.where(done > 0, o, n), nxt, state)
      return (state2, jnp.maximum(done, nxt.done)), out

    _, (xy, obs, alive, active, info) = jax.lax.scan(
        body, (state, jnp.zeros(())), jax.random.split(k_run, steps))
    f = lambda x: x.reshape((-1,) + x.shape[2:])
    return f(xy), f(obs), f(alive), f(active), jax.tree.map(f, info)

  first = jax.random.split(jax.random.PRNGKey(seed), episodes)[0]
  xy, obs, alive, active, info = jax.device_get(rollout(first))
  keep = np.nonzero(alive > 0)[0]
  if lidar:
    return _lidar_video(meta.env, xy, obs, active, info, keep, every, names, path)
  if obs.ndim != 4 or obs.shape[-1] not in (1, 3):
    return None  # not a camera env
  return _camera_video(meta.env.course, xy, obs, active, keep, every, names, path)


def _camera_video(course, xy, obs, active, keep, every, names, path):
  """Frames of a camera episode: one figure, its artists updated frame by frame (the
  course is drawn once)."""
  plt = viz.pyplot()
  fig = plt.figure(figsize=(8, 4.5))
  ax = fig.add_axes([0.0, 0.0, 0.62, 1.0])
  course.draw(ax, show_centreline=False)
  ax.axis('off')
  trails = [ax.scatter(np.empty(0), np.empty(0), s=5, color=viz.POLICY_COLOURS[p], label=name)
            for p, name in enumerate(names[:2])]
  robot, = ax.plot([], [], 'o', color='red', ms=7)
  ax.legend(loc='upper left', fontsize=8)
  cam = fig.add_axes([0.64, 0.35, 0.35, 0.45])
  cam.axis('off')
  rgb = (lambda t: obs[t]) if obs.shape[-1] == 3 else (lambda t: np.repeat(obs[t], 3, -1))
  image = cam.imshow(rgb(keep[0]), interpolation='nearest')
  title = cam.set_title('', fontsize=10)
  step = fig.text(0.64, 0.25, '', fontsize=9)
  frames = []
  for t in keep[::every]:
    upto = keep[keep <= t]
    for p, trail in enumerate(trails):
      trail.set_offsets(xy[upto[active[upto] == p]].reshape(-1, 2))
    robot.set_data([xy[t, 0]], [xy[t, 1]])
    image.set_data(rgb(t))
    title.set_text(f'camera   active: {names[int(active[t])]}')
    title.set_color(viz.POLICY_COLOURS[int(active[t])])
    step.set_text(f'step {int(t)}')
    frames.append(viz.figure_to_array(fig, close=False))
  plt.close(fig)
  return viz.write_video(str(path), frames, fps=15)


def _lidar_video(env, xy, obs, active, info, keep, every, names, path):
  """Frames of a LIDAR episode. Step t shows what the robot saw when it took step t:
  pose, obstacles and scan before the step (`MetaEnv` traces them so)."""
  plt = viz.pyplot()
  c = env.config
  n = c.lidar_rays
  ang = lidar_angles(n)
  course = env.course
  frames = []
  for t in keep[::every]:
    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_axes([0.02, 0.06, 0.58, 0.88])
    course.draw(ax, show_centreline=False)
    if 'obstacle_xy' in info:
      env.draw_scene(ax, {'obstacle_xy': info['obstacle_xy'][t]})
    upto = keep[keep <= t]
    for p, name in enumerate(names):
      sel = upto[active[upto] == p]
      ax.scatter(xy[sel, 0], xy[sel, 1], s=4, color=viz.POLICY_COLOURS[p % 5], label=name,
                 zorder=5)
    scan = np.asarray(obs[t][-n:])
    colour = viz.POLICY_COLOURS[int(active[t]) % 5]
    pos = np.asarray(info['xy'][t])
    if 'yaw' in info:
      yaw = float(info['yaw'][t])
      hit = scan < c.lidar_max_range - 1e-3
      wx = pos[0] + scan * np.cos(ang + yaw)
      wy = pos[1] + scan * np.sin(ang + yaw)
      ax.scatter(wx[hit], wy[hit], s=2, color='red', zorder=6)
      ax.arrow(pos[0], pos[1], 0.25 * np.cos(yaw), 0.25 * np.sin(yaw), width=0.03,
               color=colour, zorder=7)
    else:
      ax.plot(*pos, 'o', color=colour, ms=7, zorder=7)
    ax.legend(loc='upper left', fontsize=8, markerscale=3)
    ax.set_title(f'step {int(t)}   active: {names[int(active[t])]}', color=colour)
    pol = fig.add_axes([0.655, 0.14, 0.29, 0.68], projection='polar')  # room for the 270° label
    pol.set_theta_zero_location('N')  # the robot's forward is up
    if obs[t].shape[-1] >= 2 * n:
      pol.plot(np.append(ang, ang[0]), np.append(obs[t][-2 * n:-n], obs[t][-2 * n]),
               color='0.7', lw=1, label='previous scan')
    pol.plot(np.append(ang, ang[0]), np.append(scan, scan[0]), color=colour, lw=1.5,
             label='scan')
    pol.set_rmax(c.lidar_max_range)
    pol.set_title('LIDAR (forward up)', fontsize=10)
    pol.legend(loc='lower left', bbox_to_anchor=(-0.1, -0.15), fontsize=8)
    frames.append(viz.figure_to_array(fig))
  return viz.write_video(str(path), frames, fps=15)


def plot_layouts(rows, env_name, episodes, path, pooled=None):
  """Success and reward per layout (top); with `pooled`, below them the learned row
  minus each other row per layout and over all layouts, with paired intervals."""
  plt = viz.pyplot()
  seeds = sorted({r['course_seed'] for r in rows})
  names = list(dict.fromkeys(r['policy'] for r in rows))
  at = {(r['policy'], r['course_seed']): r for r in rows}
  colours = {n: f'C{j}' for j, n in enumerate(names)}
  rows_of = 2 if pooled else 1
  stacked = len(seeds) > 8  # then one panel a row: side by side it grows too wide to read
  if stacked:
    fig, grid = plt.subplots(2 * rows_of, 1, squeeze=False,
                             figsize=(max(11, 0.6 * len(seeds) + 3), 3.6 * 2 * rows_of))
    axes = grid.reshape(rows_of, 2)
  else:  # success beside reward
    fig, axes = plt.subplots(rows_of, 2, squeeze=False,
                             figsize=(max(11, 1.6 * len(seeds) + 4), 7.5 if pooled else 4))
  width = 0.8 / len(names)
  for j, n in enumerate(names):
    x = np.arange(len(seeds)) + (j - (len(names) - 1) / 2) * width
    rs = [at[(n, s)] for s in seeds]
    axes[0, 0].bar(x, [100 * r['success_rate'] for r in rs], width, label=n, color=colours[n],
                   yerr=[[100 * (r['success_rate'] - r['success_ci95_lo']) for r in rs],
                         [100 * (r['success_ci95_hi'] - r['success_rate']) for r in rs]])
    axes[0, 1].bar(x, [r['return_mean'] for r in rs], width, label=n, color=colours[n],
                   yerr=[r['return_ci95'] for r in rs])
  for ax, label in zip(axes[0], ('success (%)', 'average cumulative reward')):
    ax.set_xticks(np.arange(len(seeds)), [str(s) for s in seeds])
    ax.set_xlabel('layout (course_seed)')
    ax.set_ylabel(label)
  if pooled:
    others = list(pooled)
    width = 0.8 / len(others)
    ticks = [str(s) for s in seeds] + ['all']
    for j, n in enumerate(others):
      ds = [at[(n, s)]['paired_learned_minus'] for s in seeds] + [pooled[n]]
      x = np.arange(len(ticks)) + (j - (len(others) - 1) / 2) * width
      for ax, key, scale in ((axes[1, 0], 'success_diff', 100), (axes[1, 1], 'return_diff', 1)):
        ax.bar(x, [scale * d[key] for d in ds], width, color=colours[n], hatch='//',
               edgecolor='white', yerr=[scale * d[f'{key}_ci95'] for d in ds])
    for ax, label in zip(axes[1], ('success difference (points)', 'reward difference')):
      ax.axhline(0, color='0.3', lw=0.8)
      ax.set_xticks(np.arange(len(ticks)), ticks)
      ax.set_xlabel('layout (course_seed); all: every episode of every layout')
      ax.set_ylabel(label)
      ax.set_title(f'{LEARNED} minus the row of that colour, episode by episode', fontsize=9)
  # One legend below the panels: inside one it hides bars.
  handles, labels = axes[0, 0].get_legend_handles_labels()
  fig.legend(handles, labels, loc='lower center', ncol=len(names), fontsize=8, frameon=False)
  fig.suptitle(f'{env_name}: selectors on other layouts ({episodes} episodes each, 95% CI)')
  legend_room = (0.04 if pooled else 0.07) / (2 if stacked else 1)  # of the figure's height
  fig.tight_layout(rect=(0, legend_room, 1, 1))
  return viz.save_figure(fig, str(path))


def plot_sweep_n(rows, env_name, episodes, path):
  plt = viz.pyplot()
  fig, axes = plt.subplots(1, 2, figsize=(10, 4.3))
  for j, name in enumerate(N_FREE):  # a selector keeps its colour whichever rows run
    sel = [r for r in rows if r['policy'] == name]
    if not sel:
      continue
    ns = [r['n_steps'] for r in sel]
    axes[0].errorbar(ns, [100 * r['success_rate'] for r in sel], fmt='o-', label=name,
                     color=f'C{j}', capsize=3,
                     yerr=[[100 * (r['success_rate'] - r['success_ci95_lo']) for r in sel],
                           [100 * (r['success_ci95_hi'] - r['success_rate']) for r in sel]])
    axes[1].errorbar(ns, [r['return_mean'] for r in sel], yerr=[r['return_ci95'] for r in sel],
                     fmt='o-', label=name, color=f'C{j}', capsize=3)
  axes[0].set_ylabel('success (%)')
  axes[1].set_ylabel('average cumulative reward')
  ns_all = sorted({r['n_steps'] for r in rows})
  for ax in axes:
    ax.set_xlabel('meta-step length N (low-level steps)')
    ax.set_xscale('log')
    ax.set_xticks(ns_all, [str(n) for n in ns_all])
    ax.minorticks_off()
  # One legend below the panels: inside one it hid a point's interval.
  handles, labels = axes[0].get_legend_handles_labels()
  fig.legend(handles, labels, loc='lower center', ncol=len(labels), fontsize=8, frameon=False)
  fig.suptitle(f'{env_name}: meta-step length sweep ({episodes} episodes per point, 95% CI)')
  fig.tight_layout(rect=(0, 0.07, 1, 1))
  return viz.save_figure(fig, str(path))
