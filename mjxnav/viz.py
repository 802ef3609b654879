"""Pictures people would rather look at than read: course maps, camera frames,
activation maps, videos. Matplotlib with the Agg backend (no display needed)."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from mjxnav import arena


def pyplot():
  import matplotlib
  matplotlib.use('Agg')
  import matplotlib.pyplot as plt
  return plt


POLICY_COLOURS = ('#1f3f99', '#7fd35f', '#e8a33d', '#c0392b', '#8e44ad')


def mujoco_camera_image(mj_model, qpos: np.ndarray, camera: str, width: int, height: int):
  """What MuJoCo's own OpenGL renderer shows from `camera` (None without OpenGL)."""
  try:
    import mujoco
    data = mujoco.MjData(mj_model)
    data.qpos[:] = qpos
    mujoco.mj_forward(mj_model, data)
    with mujoco.Renderer(mj_model, height, width) as r:
      r.update_scene(data, camera=camera)
      return r.render()
  except Exception:  # no GL context on this machine  # noqa: BLE001
    return None


def save_figure(fig, path: str) -> str:
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  fig.savefig(path, dpi=110, bbox_inches='tight')
  pyplot().close(fig)
  return path


def course_figure(course, title: str = '', frames: Sequence[tuple[str, np.ndarray]] = (),
                  pose: tuple[float, float, float] | None = None, frames_per_row: int = 2):
  """The course from above (regions, walls, start, goal) with camera frames beside it.

  `frames` are (label, uint8 (H, W, 3) image) pairs, laid out `frames_per_row` to a
  row; `pose` (x, y, yaw) marks the robot.
  """
  plt = pyplot()
  n = len(frames)
  cols = min(frames_per_row, n) if n else 0
  rows = -(-n // cols) if n else 1
  fig = plt.figure(figsize=(6.5 + 2.8 * cols, max(5.0, 2.3 * rows)))
  grid = fig.add_gridspec(rows, 1 + cols, width_ratios=[6.5] + [2.8] * cols)
  ax = fig.add_subplot(grid[:, 0])
  course.draw(ax)
  if pose is not None:
    x, y, yaw = pose
    ax.plot(x, y, 'o', color='red', ms=6)
    ax.arrow(x, y, 0.2 * np.cos(yaw), 0.2 * np.sin(yaw), width=0.015, color='red')
  if hasattr(course, 'regions'):   # a maze course: its themes
    from matplotlib.patches import Patch
    handles = [Patch(color=np.array(t.floor_rgb) / 255, label=f'region {i}: {t.name}')
               for i, t in enumerate(arena.THEMES) if i in set(course.regions.tolist())]
    ax.legend(handles=handles, loc='best', fontsize=8)
    ax.set_title(title or f'course {course.spec.name} (seed {course.seed})')
  else:                            # others label what they draw (the hexapod's block)
    ax.legend(loc='best', fontsize=8)
    ax.set_title(title or f'course {course.name}')
  for i, (label, img) in enumerate(frames):
    a = fig.add_subplot(grid[i // cols, 1 + i % cols])
    a.imshow(img, interpolation='nearest')
    a.set_title(label, fontsize=9)
    a.axis('off')
  fig.tight_layout()
  return fig


def activation_map(course, paths: Sequence[tuple[str, np.ndarray, np.ndarray]],
                   policy_names: Sequence[str], decorate=None):
  """Policy-activation maps, side by side (as in the paper's figure).

  Each path is (title, xy float (T, 2), active policy int (T,)); points with a
  negative policy index (after the episode ended) are skipped. `decorate(ax)`, if
  given, draws more of the scene on each map (e.g. obstacles).
  """
  plt = pyplot()
  fig, axes = plt.subplots(1, len(paths), figsize=(6 * len(paths), 5.5), squeeze=False)
  for ax, (title, xy, active) in zip(axes[0], paths):
    course.draw(ax, show_centreline=False)
    if decorate is not None:
      decorate(ax)
    xy, active = np.asarray(xy), np.asarray(active)
    keep = active >= 0
    for p, name in enumerate(policy_names):
      sel = keep & (active == p)
      ax.scatter(xy[sel, 0], xy[sel, 1], s=9, color=POLICY_COLOURS[p % len(POLICY_COLOURS)],
                 label=name, zorder=3)
    ax.plot(xy[keep, 0], xy[keep, 1], '-', color='k', lw=0.4, alpha=0.5, zorder=2)
    ax.legend(loc='best', fontsize=8, markerscale=2)
    ax.set_title(title)
  fig.tight_layout()
  return fig


def episode_ends(course, ends: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray, np.ndarray]],
                 policy_names: Sequence[str], maps_per_row: int = 3, decorate=None):
  """Where episodes end, over many episodes: on top, the fraction of each selector's
  episodes that got at least s metres along the course (regions shaded as on the
  floor); below, one map per selector with the end of every failed episode, coloured
  by the policy running when it ended: a cross where it collided, a ring where it
  ran out of time (or faulted).

  Each end is (title, end_xy float (E, 2), end_progress float (E,), success (E,),
  end_active int (E,), collision (E,)); `course` has `draw(ax)`, `length` and
  `region_spans()`. `decorate(ax)`, if given, draws more on each map (the obstacles).
  """
  plt = pyplot()
  cols = min(maps_per_row, len(ends))
  rows = -(-len(ends) // cols)
  # Map rows as tall as the course's aspect needs (draw() fixes it), plus the title.
  span = course.walls[:, :2].max(0) - course.walls[:, :2].min(0) + 0.6
  map_h = 5.2 * span[1] / span[0] + 1.1
  fig = plt.figure(figsize=(5.2 * cols, 3.4 + map_h * rows))
  grid = fig.add_gridspec(1 + rows, cols, height_ratios=[3.4] + [map_h] * rows)
  ax = fig.add_subplot(grid[0, :])
  for s0, s1, region in course.region_spans():
    ax.axvspan(s0, s1, color=np.array(arena.THEMES[region].floor_rgb) / 255, alpha=0.25, lw=0)
  s = np.linspace(0.0, course.length, 400)
  for i, (title, _, progress, success, _, _) in enumerate(ends):
    reached = np.where(np.asarray(success) > 0, course.length, np.asarray(progress) * course.length)
    # Dash patterns keep equal curves (e.g. a switcher that never switches and the
    # policy it runs) visible on top of each other.
    ax.plot(s, (reached[None, :] >= s[:, None]).mean(1), lw=1.8, label=title, color=f'C{i}',
            ls=('-', '--', ':', '-.')[i % 4])
  ax.set_xlim(0.0, course.length)
  ax.set_ylim(0.0, 1.02)
  ax.set_xlabel('distance along the course (m)')
  ax.set_ylabel('fraction of episodes that got there')
  ax.set_title(f'How far along the course the episodes got ({len(ends[0][2])} per policy)')
  ax.legend(fontsize=8, loc='best')
  for k, (title, xy, _, success, active, collision) in enumerate(ends):
    ax = fig.add_subplot(grid[1 + k // cols, k % cols])
    course.draw(ax, show_centreline=False)
    if decorate is not None:
      decorate(ax)
    failed = np.asarray(success) <= 0
    hit = failed & (np.asarray(collision) > 0)
    xy, active = np.asarray(xy), np.asarray(active)
    for p, name in enumerate(policy_names):
      colour = POLICY_COLOURS[p % len(POLICY_COLOURS)]
      crashed, timed_out = hit & (active == p), failed & ~hit & (active == p)
      if crashed.any():
        ax.scatter(xy[crashed, 0], xy[crashed, 1], s=14, marker='x', lw=1.0, alpha=0.6,
                   zorder=3, color=colour, label=f'{name}: {crashed.sum()} collided')
      if timed_out.any():
        ax.scatter(xy[timed_out, 0], xy[timed_out, 1], s=16, marker='o', lw=1.0, alpha=0.6,
                   zorder=3, facecolors='none', edgecolors=colour,
                   label=f'{name}: {timed_out.sum()} out of time')
    if failed.any():
      ax.legend(loc='best', fontsize=7, title='ended under', title_fontsize=7)
    ax.set_title(f'{title}\n{int((~failed).sum())} of {len(failed)} reached the goal', fontsize=9)
  fig.tight_layout()
  return fig


CURVE_METRICS = ('eval/success_rate', 'eval/return_mean', 'train/return_mean', 'train/loss')


def learning_curves(runs: Sequence[tuple[str, Sequence[dict]]],
                    metrics: Sequence[str] = CURVE_METRICS, x: str = 'env_steps',
                    x_label: str | None = None):
  """One panel per metric, one line per run, against `x` (env steps by default;
  `x_label` names the axis, e.g. 'meta-steps' for a meta-policy's run).

  `runs` are (label, metrics.jsonl rows) pairs (`dqn.read_metrics`); a metric a run
  never logged is left out of its panel (eval/* rows exist only where it evaluated).
  """
  plt = pyplot()
  cols = min(2, len(metrics))
  rows = -(-len(metrics) // cols)
  fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 3.6 * rows), squeeze=False)
  for ax, metric in zip(axes.flat, metrics):
    for i, (label, data) in enumerate(runs):
      pts = [(r[x], r[metric]) for r in data if metric in r and x in r]
      if pts:
        xs, ys = zip(*pts)
        ax.plot(xs, ys, 'o-' if metric.startswith('eval/') else '-', ms=3, lw=1.4,
                color=POLICY_COLOURS[i] if len(runs) <= len(POLICY_COLOURS) else None,
                label=label)
    ax.set_title(metric)
    ax.set_xlabel(x_label or x.replace('_', ' '))
    ax.grid(alpha=0.3)
    if metric.endswith('success_rate'):
      ax.set_ylim(-0.02, 1.02)
  for ax in list(axes.flat)[len(metrics):]:
    ax.axis('off')
  axes.flat[0].legend(fontsize=8)
  fig.tight_layout()
  return fig


def write_video(path: str, frames: Sequence[np.ndarray], fps: int = 10) -> str:
  """Writes uint8 (H, W, 3) frames as MP4 (imageio-ffmpeg) or, failing that, GIF."""
  import imageio.v2 as imageio
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  if path.endswith('.mp4'):
    try:
      imageio.mimsave(path, list(frames), fps=fps, macro_block_size=1)
      return path
    except Exception:  # no ffmpeg backend  # noqa: BLE001
      path = path[:-4] + '.gif'
  # imageio's pillow GIF writer takes the frame duration in milliseconds.
  imageio.mimsave(path, list(frames), duration=1000.0 / fps, loop=0)
  return path


def figure_to_array(fig, close: bool = True) -> np.ndarray:
  """Renders a matplotlib figure to uint8 (H, W, 3) (and closes it unless `close` is
  False: a video's frames update one figure)."""
  fig.canvas.draw()
  img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
  if close:
    pyplot().close(fig)
  return img
