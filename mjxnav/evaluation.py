"""The paper's evaluation: the table, the activation maps, the video, the N sweep.

`eval_table` compares, on one compound course and in one jitted sweep:
  meta-policy (learned)   the meta DQN's greedy choice every N steps
  hand-crafted            the env's `handcrafted_selector(low)` where it has one (e.g.
                          turtlebot-dynamic: yield while a moving box threatens), else
                          the true region label -> policy (pi1 in region 0, pi2 in 1)
  hand-crafted, look-ahead  (Turtlebot courses) the label of the path one meta-step of
                          driving ahead (N x 5 cm): it hands over before a new region
  hand-crafted, by sight  (Turtlebot, RGB) no label: pi2 while the bottom of the
                          frame shows the dark theme's colours, every N steps
  low-level (compound)    one DQN trained directly on the compound course (optional)
  pi1 alone, pi2 alone    each elementary policy on the whole course (named policies
                          of the env, e.g. 'drive', 'yield', are labelled by name)
and writes `table.md`, `results.json`, `episodes.npz` (every episode's outcome),
`activation_map.png` and (optionally) a video:
top-down view with the camera image beside it, or, for a LIDAR env, the scan. On
Turtlebot courses also `episode_ends.png` and a table (in `table.md` and
`results.json['reached']`) of how far along the course each selector's episodes got:
which blocks they entered, and where and under which policy they ended.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import arena, hier
from mjxnav.errors import CheckpointError, ConfigError

LEARNED = 'meta-policy (learned)'
HANDCRAFTED = 'hand-crafted meta-policy'
HANDCRAFTED_AHEAD = 'hand-crafted, one meta-step look-ahead'
HANDCRAFTED_SIGHT = 'hand-crafted, by sight'
SINGLE = 'low-level policy (compound env.)'
# The selectors of the N sweep: their rule means the same at every N.
_N_FREE = (LEARNED, HANDCRAFTED, HANDCRAFTED_SIGHT)
# Short names of the table's rows (`policies=`, the CLI's --policies); each
# elementary policy's row 'NAME alone' is NAME.
SHORT_NAMES = {LEARNED: 'learned', HANDCRAFTED: 'region', HANDCRAFTED_AHEAD: 'ahead',
               HANDCRAFTED_SIGHT: 'sight', SINGLE: 'single'}


def short_name(selector: str) -> str:
  """The short name of a row of the table ('learned', 'sight', 'pi1', ...)."""
  return SHORT_NAMES.get(selector, selector.removesuffix(' alone'))


def keep_policies(selectors: dict, policies: Sequence[str] | None) -> dict:
  """The selectors named in `policies` (short names), in the table's order; all of
  them for None. The rows run one after another, so a subset is cheaper, and a kept
  row plays the same episodes as in the full table (`hier.make_evaluator`)."""
  if policies is None:
    return selectors
  by_short = {short_name(k): k for k in selectors}
  bad = [p for p in policies if p not in by_short]
  if bad or not policies:
    raise ConfigError(f'unknown policies {", ".join(bad) or "(none given)"}; this table has: '
                      f'{", ".join(by_short)}')
  wanted = set(policies)
  return {k: v for k, v in selectors.items() if short_name(k) in wanted}


def check_sweep_policies(policies: Sequence[str] | None) -> None:
  """Raises ConfigError when `policies` leaves the N sweep none of its selectors."""
  free = [short_name(k) for k in _N_FREE]
  if policies is not None and not set(policies) & set(free):
    raise ConfigError(f'the N sweep runs only {", ".join(free)}; --policies names none of them')


def read_meta_spec(meta_dir: str | Path) -> dict:
  """A `train-meta` run's meta_env.json: the env, the low-level policies (`low`), N
  (`n_steps`) and the env options it trained with."""
  path = Path(meta_dir) / 'meta_env.json'
  if not path.exists():
    raise CheckpointError(f'{meta_dir} has no meta_env.json: is it a `mjxnav train-meta` run?')
  try:
    spec = json.loads(path.read_text())
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise CheckpointError(f'{path} is corrupt ({e}): delete it and run `mjxnav train-meta '
                          '--resume` with the run\'s --low and --n-steps, which writes it again') from None
  missing = [k for k in ('low', 'n_steps') if not isinstance(spec, dict) or k not in spec]
  if missing:
    raise CheckpointError(f'{path} lacks {", ".join(missing)}: not a `mjxnav train-meta` run\'s spec')
  return spec


def _eval_env_kwargs(spec: dict, env_kwargs: dict | None) -> dict:
  """The meta-policy's env options (camera size, reward, episode length...) with
  `env_kwargs` (`--env-set`) on top; episodes start at the start of the course, on
  its layout (course_seed), not a training pool's, unless `env_kwargs` say so."""
  trained = {k: v for k, v in spec.get('env_kwargs', {}).items()
             if k not in ('random_start_fraction', 'layout_pool')}
  return {**trained, **(env_kwargs or {})}


def build(env_name: str, low: Sequence[str], n_steps: int, meta_dir: str | None,
          single: str | None = None, env_kwargs: dict | None = None,
          table: Sequence[int] | None = None, trace_obs: bool = False,
          trace_info: Sequence[str] = (), policies: Sequence[str] | None = None):
  """The combined meta-env and the selectors of the table (only those named in
  `policies`, short names as `short_name` gives them, when given).

  Returns (meta_env, selectors dict, policy_names).
  """
  from mjxnav import runner
  low = list(low)
  specs = low + ([single] if single else [])
  meta = hier.build_meta_env(env_name, specs, n_steps, env_kwargs,
                             names=[f'pi{i + 1}' for i in range(len(low))] +
                             (['compound'] if single else []))
  all_names = policy_names(meta.env, low, single)
  names = all_names[:len(low)]
  if trace_obs or trace_info:
    meta = hier.MetaEnv(meta.env, meta.policies, n_steps, meta.share_state,
                        trace_obs=trace_obs, trace_info=trace_info)
  selectors = {}
  if meta_dir:
    params, info = runner.load_policy(meta_dir)
    if info['num_actions'] != len(low):
      raise CheckpointError(f'the meta-policy in {meta_dir} picks among '
                            f'{info["num_actions"]} policies, but {len(low)} were given')
    runner.check_compatible({**info, 'num_actions': meta.num_actions}, meta)
    policy = runner.greedy_policy(params, info)
    selectors[LEARNED] = hier.greedy_selector(lambda p, o: policy.network.apply(p, o), params)
  if len(low) < 2:
    pass  # a switcher hands each region its own policy: with one there is no switching
  elif hasattr(meta.env, 'handcrafted_selector'):
    selectors[HANDCRAFTED] = meta.env.handcrafted_selector(low)
  else:
    table = list(table or range(len(low)))
    selectors[HANDCRAFTED] = hier.region_selector(table)
    if hasattr(meta.env, 'lookahead_selector'):
      # The same labels one meta-step ahead: a hand-over before the new region, where
      # the paper's switcher (above) hands over inside it, after the other policy met
      # the new theme's first walls.
      selectors[HANDCRAFTED_AHEAD] = meta.env.lookahead_selector(
          table, meta.env.meta_step_distance(n_steps))
    if hasattr(meta.env, 'sight_selector') and meta.env.config.obs == 'rgb':
      # What the camera shows instead of a label: the same frame the learned
      # meta-policy sees, read by a fixed colour rule.
      selectors[HANDCRAFTED_SIGHT] = meta.env.sight_selector(table)
  if single:
    selectors[SINGLE] = hier.constant_selector(len(low))
  for i, n in enumerate(names):
    selectors[f'{n} alone'] = hier.constant_selector(i)
  return meta, keep_policies(selectors, policies), all_names


def policy_names(env, low: Sequence[str], single: str | None = None) -> list[str]:
  """The names `build` gives the low-level policies (for maps and legends): the env's
  named policies (as `hier.load_low_level` resolves them) keep theirs, the others
  are pi1, pi2..., and the single compound policy is 'compound'."""
  named = env.named_policies() if hasattr(env, 'named_policies') else {}
  return ([s if s in named else f'pi{i + 1}' for i, s in enumerate(low)] +
          (['compound'] if single else []))


def _course_env(env_name: str, env_kwargs: dict):
  """The env alone, for a course's maps where no policy need run."""
  from mjxnav import envs
  return envs.make(env_name, **env_kwargs)


def eval_table(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
               n_steps: int | None = None, single: str | None = None,
               episodes: int = 1000, table_episodes: int = 10, seed: int = 0,
               env_kwargs: dict | None = None, video: bool = True,
               max_meta_steps: int | None = None,
               policies: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the table's sweep and writes its outputs into `out_dir`. Returns results.

  `policies`: only these rows (short names: learned, region, ahead, sight, single,
  pi1, ...; `short_name`); default all. Run again into the same `out_dir` with the
  same policies (checkpoints unchanged) and settings, the episodes are read back from
  its episodes.npz, not evaluated again (the video is made again).
  """
  if episodes < 1 or table_episodes < 1:
    raise ConfigError('episodes and table_episodes must be >= 1')
  spec = read_meta_spec(meta_dir) if meta_dir else {}
  n_steps = int(n_steps or spec.get('n_steps') or 10)
  env_kwargs = _eval_env_kwargs(spec, env_kwargs)
  if meta_dir and n_steps != spec['n_steps']:
    print(f'note: the meta-policy was trained with N={spec["n_steps"]}, evaluated at N={n_steps}')
  if len(low) < 2:
    print(f'note: one low-level policy ({", ".join(low) or "none"}): the table has no '
          'hand-crafted rows (they switch between two)')
  meta, selectors, names = build(env_name, low, n_steps, meta_dir, single, env_kwargs,
                                 policies=policies)
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  # Run again into the same out_dir (e.g. after a layout sweep behind it was
  # interrupted), the table's episodes are read back from episodes.npz.
  fingerprints = _fingerprints(low, meta_dir, single)
  key = _results_key(env_name, fingerprints, env_kwargs, n_steps, episodes, seed, policies,
                    max_meta_steps=max_meta_steps)
  cache = out / 'episodes.npz'
  t0 = time.perf_counter()
  results, cached = _read_back_or_evaluate('the table', cache, key, lambda: hier.make_evaluator(
      meta, selectors, episodes, max_meta_steps=max_meta_steps)(jax.random.PRNGKey(seed)))
  wall = time.perf_counter() - t0
  table = hier.format_table(results, first=table_episodes)
  header = (f'{env_name}, N = {n_steps}, {episodes} episodes per policy '
            f'(first {table_episodes} as in the paper), seed {seed}\n\n')
  summary = {name: r.summary() | {f'first{table_episodes}': r.summary(table_episodes)}
             for name, r in results.items()}
  record = {'env': env_name, 'n_steps': n_steps, 'episodes': episodes, 'seed': seed,
            'low': list(low), 'single': single, 'meta_dir': meta_dir,
            'wall_s_incl_compile': wall, 'device': str(jax.devices()[0]),
            'results': summary}
  if cached:
    record['read_back_from'] = str(cache)  # then the wall time is the read's
  if LEARNED in results and len(results) > 1:
    # Every row plays the same episodes, so the learned row's lead over each other row
    # has an interval of its own, tighter than the two rows' intervals side by side.
    record['paired'] = hier.paired_against(results, LEARNED)
    table += '\n\n' + hier.format_paired(results, LEARNED)
  course = getattr(meta.env, 'course', None)
  ends = hasattr(course, 'region_spans')  # courses with blocks along a path
  if ends:
    record['reached'] = reached_blocks(results, course)
    if len(course.region_spans()) > 1:  # with one block it would only repeat success
      table += '\n\n' + format_reached(record['reached'])
  (out / 'table.md').write_text(header + table + '\n')
  (out / 'results.json').write_text(json.dumps(record, indent=1))
  files = [out / 'table.md', out / 'results.json', cache]
  # Only the low-level policies: the single compound policy is run alone, never picked.
  files.append(write_activation_maps(meta, results, names[:len(low)], out / 'activation_map.png'))
  if ends:
    files.append(write_episode_ends(course, results, names, out / 'episode_ends.png'))
  if video and LEARNED in selectors:
    files.append(write_episode_video(env_name, low, n_steps, meta_dir, out / 'episode.mp4',
                                     env_kwargs=env_kwargs, seed=seed, episodes=episodes,
                                     max_meta_steps=max_meta_steps))
  record['files'] = [str(f) for f in files if f is not None]  # what was written, in order
  print(header + table)
  return record


EPISODE_FIELDS = ('returns', 'success', 'length', 'collision', 'end_xy', 'end_progress',
                  'end_active')


def write_episodes(results, path, fields: Sequence[str] = EPISODE_FIELDS, **extra) -> Path:
  """Every episode's outcome, for analyses the table does not make (e.g. paired
  comparisons: episode i starts from the same key under every policy, and a row's
  episodes do not depend on the other rows evaluated with it). `policies` (S,) names
  the rows; each of `fields` is (S, E, ...) as in `hier.EvalResult`; `extra` arrays
  are stored beside them."""
  np.savez_compressed(path, policies=np.array(list(results)), **extra,
                      **{f: np.stack([getattr(r, f) for r in results.values()])
                         for f in fields})
  return Path(path)


def reached_blocks(results, course) -> dict[str, dict[str, float]]:
  """Per selector, the fraction of its episodes that got into each block of the
  course after the first ('dark 1', 'brick 2', ...; blocks numbered per theme) and
  that reached the goal: where along the course the episodes are lost."""
  from mjxnav import arena
  seen: dict[str, int] = {}
  starts = []
  for s0, _, region in course.region_spans():
    theme = arena.THEMES[region].name
    seen[theme] = seen.get(theme, 0) + 1
    starts.append((f'{theme} {seen[theme]}', s0))
  out = {}
  for sel, r in results.items():
    got = np.where(r.success > 0, course.length, r.end_progress * course.length)
    out[sel] = {label: float((got >= s0).mean()) for label, s0 in starts[1:]}
    out[sel]['goal'] = float((r.success > 0).mean())
  return out


def format_reached(reached: dict[str, dict[str, float]]) -> str:
  """Markdown: selectors x blocks, the % of episodes that got into each."""
  cols = list(next(iter(reached.values())))
  lines = ['Episodes that got into each block of the course (%):', '',
           '| policy | ' + ' | '.join(cols) + ' |', '|---|' + '---|' * len(cols)]
  for sel, row in reached.items():
    lines.append(f'| {sel} | ' + ' | '.join(f'{100 * row[c]:.1f}' for c in cols) + ' |')
  return '\n'.join(lines)


def write_episode_ends(course, results, names, path):
  from mjxnav import viz
  ends = [(title, r.end_xy, r.end_progress, r.success, r.end_active) for title, r in results.items()]
  fig = viz.episode_ends(course, ends, names)
  return viz.save_figure(fig, str(path))


def write_activation_maps(meta, results, names, path):
  from mjxnav import viz
  course = getattr(meta.env, 'course', None)
  if course is None or not hasattr(course, 'draw'):
    return None
  paths = []
  for title in (LEARNED, HANDCRAFTED, HANDCRAFTED_AHEAD, HANDCRAFTED_SIGHT):
    if title in results:
      r = results[title]
      paths.append((title, r.trace_xy[0], r.trace_active[0]))
  if not paths:
    return None
  fig = viz.activation_map(course, paths, names, decorate=getattr(meta.env, 'draw_scene', None))
  return viz.save_figure(fig, str(path))


def _lidar_video_info(env) -> tuple[str, ...]:
  """Low-level info keys the LIDAR video draws, where the env has them."""
  spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  return ('xy',) + tuple(k for k in ('yaw', 'obstacle_xy') if k in spec.info)


def write_episode_video(env_name, low, n_steps, meta_dir, path, env_kwargs=None, seed=0,
                        every: int = 2, episodes: int = 1, max_meta_steps: int | None = None):
  """One episode of the learned meta-policy: top-down view with the active policy
  annotated, and beside it the camera image or, for a LIDAR env, the scan (a polar
  plot, and its returns drawn on the map; moving obstacles where they are). MP4 (or
  GIF without ffmpeg). It is the first of the table's `episodes` episodes from `seed`
  (its keys, as `hier.make_evaluator` gives them; alone, not in a batch, its physics
  may round apart late in the episode), of at most `max_meta_steps` meta-steps."""
  from mjxnav import envs
  probe = envs.make(env_name, **dict(env_kwargs or {}))
  lidar = getattr(getattr(probe, 'config', None), 'obs', None) == 'lidar'
  trace_info = _lidar_video_info(probe) if lidar else ()
  del probe
  meta, selectors, names = build(env_name, low, n_steps, meta_dir, None, env_kwargs,
                                 trace_obs=True, trace_info=trace_info)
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
  course = meta.env.course
  from mjxnav import viz
  plt = viz._plt()
  frames = []
  for j, t in enumerate(keep[::every]):
    fig = plt.figure(figsize=(8, 4.5))
    ax = fig.add_axes([0.0, 0.0, 0.62, 1.0])
    course.draw(ax, show_centreline=False)
    ax.set_xlabel('')
    upto = keep[keep <= t]
    for p, name in enumerate(names[:2]):
      sel = upto[active[upto] == p]
      ax.scatter(xy[sel, 0], xy[sel, 1], s=5, color=viz.POLICY_COLOURS[p], label=name)
    ax.plot(*xy[t], 'o', color='red', ms=7)
    ax.legend(loc='lower right', fontsize=8)
    cam = fig.add_axes([0.64, 0.35, 0.35, 0.45])
    img = obs[t] if obs.shape[-1] == 3 else np.repeat(obs[t], 3, -1)
    cam.imshow(img, interpolation='nearest')
    cam.axis('off')
    cam.set_title(f'camera   active: {names[int(active[t])]}', fontsize=10,
                  color=viz.POLICY_COLOURS[int(active[t])])
    fig.text(0.64, 0.25, f'step {int(t)}', fontsize=9)
    frames.append(viz.figure_to_array(fig))
  return viz.write_video(str(path), frames, fps=15)


def _lidar_video(env, xy, obs, active, info, keep, every, names, path):
  """Frames of a LIDAR episode. Step t shows what the robot saw when it took step t:
  pose, obstacles and scan before the step (`MetaEnv` traces them so)."""
  from mjxnav import viz
  from mjxnav.renderer import lidar_angles
  plt = viz._plt()
  c = env.config
  n = c.lidar_rays
  ang = lidar_angles(n)
  course = env.course
  frames = []
  for t in keep[::every]:
    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_axes([0.02, 0.06, 0.58, 0.88])
    course.draw(ax, show_centreline=False)
    if hasattr(env, 'draw_scene') and 'obstacle_xy' in info:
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


def sweep_layouts(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
                  course_seeds: Sequence[int], single: str | None = None,
                  episodes: int = 256, seed: int = 0, env_kwargs: dict | None = None,
                  n_steps: int | None = None,
                  policies: Sequence[str] | None = None) -> dict[str, Any]:
  """The table's selectors on other layouts of the course (`course_seed`s), e.g.
  layouts no policy trained on: does sequencing generalise where a single policy
  trained on one layout may have learned that layout by heart?

  Where the env's layouts can be data (`envs.EnvSpec.layouts_as_data`: the
  Turtlebot courses), every layout is built at its course's standard pad
  (`arena.padding_for`, as env option `layout_pad` unless given) and one compiled
  evaluator plays them all (`hier.make_evaluator(..., layouts=True)`), the policies
  loaded once; elsewhere a layout is the model itself and compiles its own. Writes
  sweep_layouts.{json,md,png}, sweep_layouts_settings.json (what
  every layout shares: policies' fingerprints, env options, N, episodes, episode
  seed; `combine_layouts` checks it) and, on Turtlebot courses, each
  layout's episode_ends_layout{seed}.png (rows hold `reached`). Where the learned
  meta-policy is a row, each other row holds `paired_learned_minus` (its layout's
  `hier.paired_difference`), and sweep_layouts_paired.json the same over every
  layout's episodes together ('pooled') and with the layouts as the samples
  ('across_layouts', `across_layouts`, from two layouts on). The files are rewritten
  after each layout, so an interrupted sweep keeps the layouts it finished, and each
  layout's episodes go to layouts/layout{seed}.npz: run again into the same `out_dir`
  (interrupted, or with more layouts), a layout evaluated before with the same
  policies (checkpoints unchanged) and settings is read back, not evaluated again
  (and loads no policy). Returns {'rows': [...],
  'paired_pooled': {name: ...}}.
  """
  course_seeds = check_course_seeds(course_seeds)
  spec = read_meta_spec(meta_dir) if meta_dir else {}
  base_kwargs = dict(_eval_env_kwargs(spec, env_kwargs))
  n_steps = int(n_steps or spec.get('n_steps', 10))
  rows = []
  by_layout = []
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  fingerprints = _fingerprints(low, meta_dir, single)  # once: checkpoints are tens of MB
  # What every layout's episodes share, for `combine_layouts` to check runs against;
  # written with the rows (below), so an earlier sweep's rows never sit beside it.
  settings = json.dumps(_sweep_settings(
      env_name, fingerprints, base_kwargs, n_steps, episodes, seed, policies), indent=1)
  data_course = _layout_course(env_name, base_kwargs)
  evaluators = {}  # layout_pad -> an evaluator taking layouts as data
  for cs in course_seeds:
    kwargs = {**base_kwargs, 'course_seed': cs}
    if data_course and 'layout_pad' not in kwargs:
      kwargs['layout_pad'] = arena.padding_for(data_course, cs).as_tuple()
    key = _results_key(env_name, fingerprints, kwargs, n_steps, episodes, seed, policies)
    built = {}

    def evaluate():
      if not data_course:
        meta, selectors, _ = build(env_name, low, n_steps, meta_dir, single, kwargs,
                                   policies=policies)
        built['env'] = meta.env
        return hier.make_evaluator(meta, selectors, episodes, keep_traces=1)(jax.random.PRNGKey(seed))
      pad = tuple(kwargs['layout_pad'])
      if pad in evaluators:
        built['env'] = _course_env(env_name, kwargs)
      else:
        meta, selectors, _ = build(env_name, low, n_steps, meta_dir, single, kwargs,
                                   policies=policies)
        built['env'] = meta.env
        evaluators[pad] = hier.make_evaluator(meta, selectors, episodes, keep_traces=1,
                                              layouts=True)
      return evaluators[pad](jax.random.PRNGKey(seed), built['env'].layout_arrays())
    res, _ = _read_back_or_evaluate(f'layout {cs}', out / 'layouts' / f'layout{cs}.npz', key,
                                    evaluate)
    by_layout.append(res)
    # Read back, the layout's maps need its course but no policy (seconds each to load).
    env = built['env'] if built else _course_env(env_name, kwargs)
    names = policy_names(env, low, single)
    course = getattr(env, 'course', None)
    reached = reached_blocks(res, course) if hasattr(course, 'region_spans') else {}
    paired = hier.paired_against(res, LEARNED)
    for name, r in res.items():
      rows.append({'course_seed': cs, 'policy': name, **r.summary(),
                   **({'reached': reached[name]} if reached else {}),
                   **({'paired_learned_minus': paired[name]} if name in paired else {})})
    if reached:
      write_episode_ends(course, res, names, out / f'episode_ends_layout{cs}.png')
    print(f'layout {cs}: ' + ', '.join(
        f'{name} {100 * r.success.mean():.1f}% / {r.returns.mean():.1f}' for name, r in res.items()))
    # A layout takes minutes on a CPU: what is done is on disk before the next starts.
    (out / _SWEEP_SETTINGS).write_text(settings)
    pooled = _write_layouts(out, rows, by_layout, course_seeds[:len(by_layout)],
                            env_name, episodes)
  return {'rows': rows, 'paired_pooled': pooled}


def _layout_course(env_name: str, env_kwargs: dict) -> str | None:
  """The course whose layouts `sweep_layouts` plays as data in env `env_name`, or None
  where the env's layouts are not data (then each compiles on its own)."""
  from mjxnav import envs
  if env_name not in {s.name for s in envs.registered_envs()}:
    return None
  spec = envs.spec(env_name)
  return env_kwargs.get('course', spec.kwargs.get('course')) if spec.layouts_as_data else None


def _fingerprint(spec: str | None):
  """What identifies a policy for `_results_key`: its name, or a digest of a run
  directory's checkpoints and settings files, or of every file of a checkpoint
  directory given itself (a retrained run differs; the same run copied or cloned
  elsewhere does not)."""
  if spec is None:
    return None
  path = Path(hier.resolve_run_dir(spec))
  if not path.is_dir():
    return spec
  if (path / 'checkpoints').is_dir():  # a run directory
    files = [*path.glob('*.json'), *(path / 'checkpoints').rglob('*')]
  else:  # its checkpoints/, checkpoints/best or checkpoints/last (`runner.load_policy`)
    files = list(path.rglob('*'))
  files = sorted(f for f in files if f.is_file())
  digest = hashlib.sha256()
  for f in files:
    digest.update(str(f.relative_to(path)).encode() + b'\0')
    with open(f, 'rb') as fh:  # streamed: a last checkpoint holds ~27 MB
      digest.update(hashlib.file_digest(fh, 'sha256').digest())
  return digest.hexdigest()


def _fingerprints(low: Sequence[str], meta_dir: str | None, single: str | None) -> dict:
  """`_fingerprint` of every policy of an evaluation, for `_results_key`."""
  return {'low': [_fingerprint(s) for s in low], 'meta': _fingerprint(meta_dir),
          'single': _fingerprint(single)}


def _results_key(env_name, fingerprints, env_kwargs, n_steps, episodes, seed,
                policies, **settings) -> str:
  """Everything an evaluation's results depend on, as a string to compare
  (`fingerprints`: `_fingerprints`'s; `settings`: any other evaluator options, e.g.
  max_meta_steps)."""
  return json.dumps({'env': env_name, **fingerprints,
                     'env_kwargs': env_kwargs, 'n_steps': n_steps, 'episodes': episodes,
                     'seed': seed, 'policies': list(policies) if policies else None,
                     'devices': jax.device_count(), **settings}, sort_keys=True, default=str)


_RESULT_FIELDS = tuple(f.name for f in dataclasses.fields(hier.EvalResult) if f.name != 'name')


def _save_results(path: Path, key: str, results: dict) -> None:
  """An evaluation's results (every `hier.EvalResult` field, as `write_episodes`
  lays them out) with their `_results_key`, so that a table or a layout sweep run
  again (interrupted, or with more layouts) need not evaluate them again; written
  whole or not at all."""
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(path.stem + '.tmp.npz')
  os.replace(write_episodes(results, tmp, _RESULT_FIELDS, key=np.array(key)), path)


def _read_back_or_evaluate(what: str, cache: Path, key: str, evaluate) -> tuple[dict, bool]:
  """(`_load_results(cache, key)`, True) if `cache` holds these results, else
  (`evaluate()`, False), saved to `cache` first."""
  results = _load_results(cache, key)
  if results is not None:
    print(f'{what}: evaluated before with the same policies and settings ({cache}); not again')
    return results, True
  results = evaluate()
  _save_results(cache, key, results)
  return results, False


def _load_results(path: Path, key: str) -> dict | None:
  """`_save_results`'s results if `path` holds them for `key`; None if absent, made
  with other policies or settings, or unreadable (then it is evaluated again)."""
  if not path.exists():
    return None
  try:
    with np.load(path, allow_pickle=False) as f:
      if 'key' not in f.files or str(f['key']) != key:  # no key: an older version's file
        return None
      return {str(name): hier.EvalResult(str(name), **{k: f[k][i] for k in _RESULT_FIELDS})
              for i, name in enumerate(f['policies'])}
  except Exception as e:  # noqa: BLE001 - a truncated or foreign file: evaluate again
    print(f'note: could not read {path} ({type(e).__name__}); evaluating again')
    return None


def _write_layouts(out: Path, rows: list[dict], by_layout: list[dict],
                   course_seeds: list[int], env_name: str, episodes: int) -> dict:
  """sweep_layouts.{json,md,png} (and sweep_layouts_paired.json) for the layouts so
  far; returns the learned row's lead over each other row pooled over them."""
  # Every layout's rows play the same episodes, so the learned row's lead pools over
  # layouts episode by episode too.
  pooled = hier.paired_against({name: hier.concat_results([res[name] for res in by_layout])
                                for name in by_layout[0]}, LEARNED)
  _write_layout_files(out, rows, pooled, course_seeds, env_name, episodes)
  return pooled


def _write_layout_files(out: Path, rows: list[dict], pooled: dict, course_seeds: list[int],
                        env_name: str, episodes: int) -> None:
  across = {name: across_layouts(rows, name) for name in pooled} if len(course_seeds) > 1 else {}
  md = format_layout_table(rows, env_name, episodes)
  if pooled:
    md += '\n\n' + format_layout_paired(rows, pooled, across)
  (out / 'sweep_layouts.json').write_text(json.dumps(rows, indent=1))
  if pooled:
    (out / 'sweep_layouts_paired.json').write_text(json.dumps(
        {'reference': LEARNED, 'course_seeds': course_seeds, 'pooled': pooled,
         **({'across_layouts': across} if across else {})}, indent=1))
  (out / 'sweep_layouts.md').write_text(md + '\n')
  _plot_layouts(rows, env_name, episodes, out / 'sweep_layouts.png', pooled)


_SWEEP_SETTINGS = 'sweep_layouts_settings.json'


def _sweep_settings(env_name, fingerprints, env_kwargs, n_steps, episodes, seed, policies) -> dict:
  """A layout sweep's `_results_key` without the layout (`env_kwargs` lack the course
  seed) or the device count (which leaves the episodes as they are), as a dict."""
  key = json.loads(_results_key(env_name, fingerprints, env_kwargs, n_steps, episodes, seed, policies))
  key.pop('devices')
  return key


def _check_same_settings(run_dirs: Sequence[str]) -> dict | None:
  """The settings every run in `run_dirs` recorded (None if one recorded none: a sweep
  older than the record, which is noted, not refused); ConfigError where two differ."""
  settings = {}
  for d in run_dirs:
    path = Path(d) / _SWEEP_SETTINGS
    try:
      settings[d] = json.loads(path.read_text())
    except FileNotFoundError:
      print(f'note: {d} records no {_SWEEP_SETTINGS} (an older sweep): not checked against '
            'the other runs; make sure it ran the same policies, episodes, seed and N')
    except json.JSONDecodeError as e:
      raise ConfigError(f'{path} is not readable JSON ({e}): run that sweep again') from None
  if not settings:
    return None
  (first, ref), *others = settings.items()
  for d, got in others:
    differ = sorted(k for k in ref.keys() | got.keys() if ref.get(k) != got.get(k))
    if differ:
      raise ConfigError(f'{d} and {first} swept with different {", ".join(differ)} '
                        f'({", ".join(f"{k}: {got.get(k)} against {ref.get(k)}" for k in differ)}): '
                        'their episodes are not the same samples, so they do not combine')
  return ref if len(settings) == len(run_dirs) else None


def combine_layouts(out_dir: str, run_dirs: Sequence[str],
                    env_name: str | None = None) -> dict[str, Any]:
  """One layout table over several `sweep_layouts` runs of the same selectors, episode
  count and episode seed on different layouts (e.g. two processes, each with its own
  seeds): writes the files `sweep_layouts` writes, except the episode-ends plots,
  into `out_dir` (`env_name` titles the table; default: the runs' recorded env). A
  layout in more than one run counts once (the last run's). The
  pooled paired differences come from each layout's own (`hier.pool_paired`), so runs
  that did not keep their episodes combine too. Runs whose recorded settings differ
  (policies, env options, N, episodes, episode seed) are refused. Returns {'rows',
  'paired_pooled'}."""
  if not run_dirs:
    raise ConfigError('give at least one layout sweep to combine')
  rows_at: dict = {}
  for d in run_dirs:
    path = Path(d) / 'sweep_layouts.json'
    try:
      run_rows = json.loads(path.read_text())
    except FileNotFoundError:
      raise ConfigError(f'{d} holds no layout sweep (no sweep_layouts.json)') from None
    except json.JSONDecodeError as e:
      raise ConfigError(f'{path} is not readable JSON ({e}): run that sweep again') from None
    rows_at.update({(r['course_seed'], r['policy']): r for r in run_rows})
  settings = _check_same_settings(run_dirs)
  env_name = env_name or (settings or {}).get('env', '')
  rows = sorted(rows_at.values(), key=lambda r: r['course_seed'])
  seeds = sorted({r['course_seed'] for r in rows})
  names = list(dict.fromkeys(r['policy'] for r in rows))
  episodes = {r['episodes'] for r in rows}
  missing = [(s, n) for s in seeds for n in names if (s, n) not in rows_at]
  if len(episodes) != 1 or missing:
    raise ConfigError('the runs do not hold the same rows with the same episode count on '
                      f'every layout (episodes {sorted(episodes)}; missing '
                      f'{missing[:4]}): combine runs of one set of selectors and --episodes')
  pooled = ({n: hier.pool_paired([r['paired_learned_minus'] for r in rows if r['policy'] == n])
             for n in names if n != LEARNED} if LEARNED in names else {})
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  _write_layout_files(out, rows, pooled, seeds, env_name, episodes.pop())
  if settings is not None:
    (out / _SWEEP_SETTINGS).write_text(json.dumps(settings, indent=1))
  else:  # unchecked: no record, not even an earlier combination's
    (out / _SWEEP_SETTINGS).unlink(missing_ok=True)
  return {'rows': rows, 'paired_pooled': pooled}


def check_course_seeds(seeds: Sequence[int], what: str = 'course seeds') -> list[int]:
  """The layouts of a layout sweep: at least one, none twice, none negative."""
  seeds = [int(s) for s in seeds]
  if not seeds:
    raise ConfigError(f'give at least one of the {what}')
  if len(set(seeds)) != len(seeds):
    raise ConfigError(f'{what} repeat: {seeds}')
  if min(seeds) < 0:
    raise ConfigError(f'{what} must be >= 0, got {seeds}')
  return seeds


def format_layout_table(rows: Sequence[dict], env_name: str = '', episodes: int | None = None) -> str:
  """Selectors x layouts: success % and mean reward per layout, and their mean."""
  seeds = sorted({r['course_seed'] for r in rows})
  names = list(dict.fromkeys(r['policy'] for r in rows))
  at = {(r['policy'], r['course_seed']): r for r in rows}
  head = f'{env_name} layouts (course_seed), {episodes} episodes each from the start\n\n' if env_name else ''
  lines = ['| policy | ' + ' | '.join(f'layout {s}: reward / success' for s in seeds) +
           ' | mean reward | mean success |', '|---|' + '---|' * (len(seeds) + 2)]
  for n in names:
    cells = [at[(n, s)] for s in seeds]
    lines.append(f'| {n} | ' + ' | '.join(
        f'{c["return_mean"]:.1f} ± {c["return_ci95"]:.1f} / {100 * c["success_rate"]:.1f}%'
        for c in cells) + f' | {np.mean([c["return_mean"] for c in cells]):.1f} | '
        f'{100 * np.mean([c["success_rate"] for c in cells]):.1f}% |')
  return head + '\n'.join(lines)


def across_layouts(rows: Sequence[dict], name: str) -> dict[str, float]:
  """The learned row's lead over row `name` with the layouts as the samples: the mean
  of the per-layout differences and its Student-t 95% interval (layouts - 1 degrees of
  freedom; NaN for one layout). The pooled interval (`paired_difference` over every
  episode) says how sure the lead is on these layouts; this one, on another layout
  drawn like them, and is the wider when the lead changes from layout to layout."""
  from scipy import stats
  diffs = [r['paired_learned_minus'] for r in rows
           if r['policy'] == name and 'paired_learned_minus' in r]
  n = len(diffs)
  t = float(stats.t.ppf(0.975, n - 1)) if n > 1 else float('nan')

  def half(x):
    return float(t * np.std(x, ddof=1) / np.sqrt(n)) if n > 1 else float('nan')
  dr = np.array([d['return_diff'] for d in diffs])
  ds = np.array([d['success_diff'] for d in diffs])
  return {'layouts': n, 'return_diff': float(dr.mean()), 'return_diff_ci95': half(dr),
          'success_diff': float(ds.mean()), 'success_diff_ci95': half(ds),
          'layouts_ahead_in_success': int((ds > 0).sum()),
          'layouts_behind_in_success': int((ds < 0).sum())}


def _paired_cell(d: dict) -> str:
  return (f'{d["return_diff"]:+.1f} ± {d["return_diff_ci95"]:.1f} / '
          f'{100 * d["success_diff"]:+.1f} ± {100 * d["success_diff_ci95"]:.1f} pts')


def format_layout_paired(rows: Sequence[dict], pooled: dict[str, dict],
                         across: dict[str, dict] | None = None) -> str:
  """The learned row minus each other row per layout (rows' `paired_learned_minus`),
  over all layouts' episodes together (`pooled`) and, with `across`
  (`across_layouts`), with the layouts as the samples; as markdown."""
  seeds = sorted({r['course_seed'] for r in rows})
  at = {(r['policy'], r['course_seed']): r['paired_learned_minus']
        for r in rows if 'paired_learned_minus' in r}
  extra = bool(across)
  lines = [f'{LEARNED}, minus each other row, episode by episode: reward / success '
           '(95% CI)' + ('; the last column takes the layouts as the samples (Student t), '
                         'for a layout not yet seen' if extra else ''), '',
           '| against | ' + ' | '.join(f'layout {s}' for s in seeds) + ' | all layouts |' +
           (' across layouts |' if extra else ''),
           '|---|' + '---|' * (len(seeds) + 1 + extra)]
  for name, d in pooled.items():
    lines.append(f'| {name} | ' + ' | '.join(_paired_cell(at[(name, s)]) for s in seeds) +
                 f' | {_paired_cell(d)} |' +
                 (f' {_paired_cell(across[name])}, ahead on {across[name]["layouts_ahead_in_success"]}'
                  f' of {across[name]["layouts"]} |' if extra else ''))
  return '\n'.join(lines)


def _plot_layouts(rows, env_name, episodes, path, pooled=None):
  """Success and reward per layout (top); with `pooled`, below them the learned row
  minus each other row per layout and over all layouts, with paired intervals."""
  from mjxnav import viz
  plt = viz._plt()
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


def sweep_n(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
            n_values: Sequence[int], episodes: int = 256, seed: int = 0,
            env_kwargs: dict | None = None,
            policies: Sequence[str] | None = None) -> dict[str, Any]:
  """Success and reward of the learned and hand-crafted meta-policies against N.

  The learned meta-policy was trained at one N; at other N it is the same network
  deciding more or less often (the paper never studies N). The region switcher and,
  where the env has one, the sight switcher do not depend on N's meaning (the
  look-ahead's distance does, and is left out). Every N and every selector run in
  one compiled sweep (`hier.make_n_sweep`). Each N's episodes go to
  sweep_n/n{N}.npz: run again into the same `out_dir` with the same policies and
  settings (the same N values), they are read back, not evaluated again (and no
  policy is loaded).
  """
  spec = read_meta_spec(meta_dir) if meta_dir else {}
  env_kwargs = _eval_env_kwargs(spec, env_kwargs)
  meta_n = int(spec.get('n_steps', max(n_values)))
  check_sweep_policies(policies)
  out = Path(out_dir)
  fingerprints = _fingerprints(low, meta_dir, None)
  key = _results_key(env_name, fingerprints, env_kwargs, meta_n, episodes, seed, policies,
                     n_values=[int(n) for n in n_values])
  caches = {n: out / 'sweep_n' / f'n{n}.npz' for n in n_values}
  res = {n: _load_results(path, key) for n, path in caches.items()}
  if all(r is not None for r in res.values()):
    print(f'N sweep: evaluated before with the same policies and settings ({out / "sweep_n"}/); '
          'not again')
  else:  # only now the policies are loaded: read back, the sweep needs none of them
    t0 = time.perf_counter()
    meta, selectors, _ = build(env_name, low, meta_n, meta_dir, None, env_kwargs)
    keep = {k: v for k, v in keep_policies(selectors, policies).items() if k in _N_FREE}
    res = hier.make_n_sweep(meta, keep, n_values, episodes)(jax.random.PRNGKey(seed))
    print(f'N sweep ({len(n_values)} values x {len(keep)} selectors x {episodes} episodes, '
          f'one compilation): {time.perf_counter() - t0:.1f} s')
    for n, path in caches.items():
      _save_results(path, key, res[n])
  rows = []
  for n, by_name in res.items():
    paired = hier.paired_against(by_name, LEARNED)  # within one N: the same episodes
    rows += [{'n_steps': n, 'policy': name, **r.summary(),
              **({'paired_learned_minus': paired[name]} if name in paired else {})}
             for name, r in by_name.items()]
  out.mkdir(parents=True, exist_ok=True)
  (out / 'sweep_n.json').write_text(json.dumps(rows, indent=1))
  (out / 'sweep_n.md').write_text(format_sweep_n(rows, env_name, episodes) + '\n')
  _plot_sweep_n(rows, env_name, episodes, out / 'sweep_n.png')
  return {'rows': rows}


def format_sweep_n(rows: Sequence[dict], env_name: str = '', episodes: int | None = None) -> str:
  """Per N and selector: reward and success with 95% intervals, and the learned row
  minus this row, episode by episode, where both ran."""
  head = f'{env_name}: against N, {episodes} episodes each from the start\n\n' if env_name else ''
  lines = [f'| N | policy | reward (95% CI) | success (95% CI) | {LEARNED} minus this row: '
           'reward / success |', '|---|---|---|---|---|']
  for r in rows:
    d = r.get('paired_learned_minus')
    lines.append(f'| {r["n_steps"]} | {r["policy"]} | {r["return_mean"]:.1f} ± '
                 f'{r["return_ci95"]:.1f} | {100 * r["success_rate"]:.1f}% '
                 f'[{100 * r["success_ci95_lo"]:.1f}, {100 * r["success_ci95_hi"]:.1f}] | '
                 f'{_paired_cell(d) if d else ""} |')
  return head + '\n'.join(lines)


def _plot_sweep_n(rows, env_name, episodes, path):
  from mjxnav import viz
  plt = viz._plt()
  fig, axes = plt.subplots(1, 2, figsize=(10, 4.3))
  for j, name in enumerate(_N_FREE):  # a selector keeps its colour whichever rows run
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
