"""Frames the learned meta-policy saw near layout 28's corner (episode 0's trace), re-rendered
at the traced positions with the heading taken from the direction of travel, and its Q-values
on them (layout28.npz: that layout's episodes from runs/heldout25_28/layouts/). From the repo root:
    python docs/results/cpu-2026-12-21-heldout32/corner_layout28.py   # 87 s on 2 cores"""
import jax.numpy as jnp
import numpy as np

from mjxnav import evaluation, runner, viz
from mjxnav.envs import base as ebase, turtlebot

A = 'mjxnav/assets/turtlebot/'
f = np.load('docs/results/cpu-2026-12-21-heldout32/layout28.npz')  # runs/heldout25_28/layouts/
xy = f['trace_xy'][0, 0]; act = f['trace_active'][0, 0]
meta, selectors, names = evaluation.build('turtlebot-compound', [A + 'pi1', A + 'pi2'], 1, A + 'meta_n2',
                                          None, {**evaluation._eval_env_kwargs(evaluation.read_meta_spec(A + 'meta_n2'), None), 'course_seed': 28})
env = meta.env
params, info = runner.load_policy(A + 'meta_n2')
pol = runner.greedy_policy(params, info)
steps = [240, 265, 280, 295, 301, 304, 307, 310]
plt = viz._plt()
fig, axes = plt.subplots(2, 4, figsize=(12, 5))
for ax, t in zip(axes.flat, steps):
  d = xy[t + 1] - xy[t - 1]; yaw = float(np.arctan2(d[1], d[0]))
  qpos = env._qpos0.at[:2].set(jnp.asarray(xy[t])).at[3:7].set(ebase.quat_mul(ebase.yaw_quat(yaw), env._quat0))
  data = env.make_data(qpos)
  frame = env._frame(data)
  obs = jnp.concatenate([frame] * env.config.frame_stack, -1) if env.config.frame_stack > 1 else frame
  q = np.asarray(pol.network.apply(params, obs[None]))[0]
  share = float(turtlebot.dark_theme_share(frame, max(1, env.config.height // 6)))
  ax.imshow(np.asarray(frame)); ax.set_axis_off()
  ax.set_title(f'step {t}: ran {names[act[t]]}\nQ pi1 {q[0]:.1f}, pi2 {q[1]:.1f}; dark {share:.2f}', fontsize=8)
  print(t, xy[t].round(2), round(yaw, 2), act[t], q.round(2), round(share, 2))
fig.suptitle('layout 28, episode 0: the learned meta-policy\'s frames before the corner (pose from the trace; heading from its direction)', fontsize=9)
fig.tight_layout()
viz.save_figure(fig, 'docs/results/cpu-2026-12-21-heldout32/corner_layout28.png')
