"""The evaluations as commands run them: the table on one course, the same rows on
other layouts (`sweep_layouts`, `combine_layouts`) and at other meta-step lengths
(`sweep_n`), each writing its files into an output directory and reading back what
was evaluated before with the same policies and settings (`cache`)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Sequence

import jax

from mjxnav import arena, envs
from mjxnav.errors import ConfigError
from mjxnav.evaluation.build import (build, eval_env_kwargs, policy_names, read_meta_spec)
from mjxnav.evaluation.cache import (fingerprint, fingerprints, load_results,
                                     read_back_or_evaluate, results_key, save_results)
from mjxnav.evaluation.engine import make_evaluator, make_n_sweep
from mjxnav.evaluation.plots import (plot_layouts, plot_sweep_n, write_activation_maps,
                                     write_episode_ends, write_episode_video)
from mjxnav.evaluation.result import concat_results
from mjxnav.evaluation.rows import LEARNED, N_FREE, check_sweep_policies, keep_policies
from mjxnav.evaluation.stats import across_layouts, paired_against, pool_paired, reached_blocks
from mjxnav.evaluation.tables import (format_layout_paired, format_layout_table, format_paired,
                                      format_reached, format_sweep_n, format_table)


def eval_table(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
               n_steps: int | None = None, single: str | None = None,
               episodes: int = 1000, table_episodes: int = 10, seed: int = 0,
               env_kwargs: dict | None = None, video: bool = True,
               max_meta_steps: int | None = None,
               policies: Sequence[str] | None = None, others: dict | None = None,
               video_name: str = 'episode.mp4') -> dict[str, Any]:
  """Runs the table's sweep and writes its outputs into `out_dir`. Returns results.

  `policies`: only these rows (short names: learned, region, ahead, sight, single,
  pi1, ...; `short_name`); default all. `others`: more learned meta-policies over the
  same low-level policies, as rows (row name -> train-meta run directory), paired
  against the learned row. `video_name`: the episode video's file (.mp4 or .gif). Run again into the same `out_dir` with the
  same policies (checkpoints unchanged) and settings, the episodes are read back from
  its episodes.npz, not evaluated again (the video is made again).
  """
  if episodes < 1 or table_episodes < 1:
    raise ConfigError('episodes and table_episodes must be >= 1')
  spec = read_meta_spec(meta_dir) if meta_dir else None
  n_steps = int(n_steps or (spec.n_steps if spec else 10))
  env_kwargs = eval_env_kwargs(spec, env_kwargs)
  if spec and n_steps != spec.n_steps:
    print(f'note: the meta-policy was trained with N={spec.n_steps}, evaluated at N={n_steps}')
  if len(low) < 2:
    print(f'note: one low-level policy ({", ".join(low) or "none"}): the table has no '
          'hand-crafted rows (they switch between two)')
  more = {'others': dict(others)} if others else {}  # (only then: tests stand in for `build`)
  meta, selectors, names = build(env_name, low, n_steps, meta_dir, single, env_kwargs,
                                 policies=policies, **more)
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  # Run again into the same out_dir (e.g. after a layout sweep behind it was
  # interrupted), the table's episodes are read back from episodes.npz.
  prints = fingerprints(low, meta_dir, single)
  if others:
    prints['others'] = {row: fingerprint(d) for row, d in others.items()}
  key = results_key(env_name, prints, env_kwargs, n_steps, episodes, seed, policies,
                    max_meta_steps=max_meta_steps)
  cache = out / 'episodes.npz'
  t0 = time.perf_counter()
  results, cached = read_back_or_evaluate('the table', cache, key, lambda: make_evaluator(
      meta, selectors, episodes, max_meta_steps=max_meta_steps)(jax.random.PRNGKey(seed)))
  if cached:
    results = _named_as_now(results, names[:len(low)])
  wall = time.perf_counter() - t0
  table = format_table(results, first=table_episodes)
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
    record['paired'] = paired_against(results, LEARNED)
    table += '\n\n' + format_paired(results, LEARNED)
  course = meta.env.course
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
    files.append(write_episode_ends(course, results, names, out / 'episode_ends.png',
                                    decorate=meta.env.draw_scene))
  if video and LEARNED in selectors:
    files.append(write_episode_video(env_name, low, n_steps, meta_dir, out / video_name,
                                     env_kwargs=env_kwargs, seed=seed, episodes=episodes,
                                     max_meta_steps=max_meta_steps,
                                     built=(meta, selectors, names)))
  record['files'] = [str(f) for f in files if f is not None]  # what was written, in order
  print(header + table)
  return record


def sweep_layouts(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
                  course_seeds: Sequence[int], single: str | None = None,
                  episodes: int = 256, seed: int = 0, env_kwargs: dict | None = None,
                  n_steps: int | None = None, policies: Sequence[str] | None = None,
                  layout_batch: int = 1, names: Sequence[str] | None = None) -> dict[str, Any]:
  """The table's selectors on other layouts of the course (`course_seed`s), e.g.
  layouts no policy trained on: does sequencing generalise where a single policy
  trained on one layout may have learned that layout by heart?

  Where the env's layouts can be data (`envs.EnvSpec.layouts_as_data`: the
  Turtlebot courses), every layout is built at its course's standard pad
  (`arena.padding_for`, as env option `layout_pad` unless given) and one compiled
  evaluator plays them all (`make_evaluator(..., layouts=True)`), the policies
  loaded once; elsewhere a layout is the model itself and compiles its own. Writes
  sweep_layouts.{json,md,png}, sweep_layouts_settings.json (what
  every layout shares: policies' fingerprints, env options, N, episodes, episode
  seed; `combine_layouts` checks it) and, on Turtlebot courses, each
  layout's episode_ends_layout{seed}.png (rows hold `reached`). Where the learned
  meta-policy is a row, each other row holds `paired_learned_minus` (its layout's
  `paired_difference`), and sweep_layouts_paired.json the same over every
  layout's episodes together ('pooled') and with the layouts as the samples
  ('across_layouts', `across_layouts`, from two layouts on). The files are rewritten
  after each layout, so an interrupted sweep keeps the layouts it finished, and each
  layout's episodes go to layouts/layout{seed}.npz: run again into the same `out_dir`
  (interrupted, or with more layouts), a layout evaluated before with the same
  policies (checkpoints unchanged) and settings is read back, not evaluated again
  (and loads no policy). `layout_batch` G > 1: layouts of one pad play G at a time
  (`make_evaluator`'s; a batch of G x `episodes` fills a GPU), each layout's episodes
  still saved on their own. `names`: the low-level policies' names (rows 'NAME alone';
  default pi1, pi2, ...). Returns {'rows': [...], 'paired_pooled': {name: ...}}.
  """
  course_seeds = check_course_seeds(course_seeds)
  spec = read_meta_spec(meta_dir) if meta_dir else None
  base_kwargs = dict(eval_env_kwargs(spec, env_kwargs))
  n_steps = int(n_steps or (spec.n_steps if spec else 10))
  rows = []
  by_layout = []
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  prints = fingerprints(low, meta_dir, single)  # once: checkpoints are tens of MB
  # What every layout's episodes share, for `combine_layouts` to check runs against;
  # written with the rows (below), so an earlier sweep's rows never sit beside it.
  settings = json.dumps(_sweep_settings(
      env_name, prints, base_kwargs, n_steps, episodes, seed, policies), indent=1)
  data_course = _layout_course(env_name, base_kwargs)
  evaluators = {}  # layout_pad -> an evaluator taking layouts as data
  ahead = {}       # course seed -> results evaluated in the batch of an earlier layout
  batch = int(layout_batch) if data_course else 1

  def layout_kwargs(cs):
    kwargs = {**base_kwargs, 'course_seed': cs}
    if data_course and 'layout_pad' not in kwargs:
      kwargs['layout_pad'] = arena.padding_for(data_course, cs).as_tuple()
    return kwargs

  named = {'names': list(names)} if names else {}  # (only then: tests stand in for `build`)

  def layout_key(cs):
    extra = {'layout_batch': batch} if batch > 1 else {}
    extra.update(named)
    return results_key(env_name, prints, layout_kwargs(cs), n_steps, episodes, seed, policies,
                       **extra)

  def cache_of(cs):
    return out / 'layouts' / f'layout{cs}.npz'

  for i, cs in enumerate(course_seeds):
    kwargs = layout_kwargs(cs)
    key = layout_key(cs)
    built = {}

    def evaluate():
      if cs in ahead:
        return ahead.pop(cs)
      if not data_course:
        meta, selectors, _ = build(env_name, low, n_steps, meta_dir, single, kwargs,
                                   policies=policies, **named)
        built['env'] = meta.env
        return make_evaluator(meta, selectors, episodes, keep_traces=0)(jax.random.PRNGKey(seed))
      pad = tuple(kwargs['layout_pad'])
      if pad in evaluators:
        built['env'] = _course_env(env_name, kwargs)
      else:
        meta, selectors, _ = build(env_name, low, n_steps, meta_dir, single, kwargs,
                                   policies=policies, **named)
        built['env'] = meta.env
        evaluators[pad] = make_evaluator(meta, selectors, episodes, keep_traces=0,
                                         layouts=True, layout_batch=batch)
      # The layouts after this one of the same pad that are not on disk yet share its batch.
      group = [cs] + [s for s in course_seeds[i + 1:]
                      if tuple(layout_kwargs(s)['layout_pad']) == pad and s not in ahead
                      and load_results(cache_of(s), layout_key(s)) is None][:batch - 1]
      env = built['env']
      arrays = [env.layout_arrays()] + [env.layout_arrays_of(s) for s in group[1:]]
      results = evaluators[pad].evaluate_layouts(jax.random.PRNGKey(seed), arrays)
      ahead.update(zip(group[1:], results[1:]))
      return results[0]
    res, cached = read_back_or_evaluate(f'layout {cs}', cache_of(cs), key, evaluate)
    # Read back, the layout's maps need its course but no policy (seconds each to load).
    env = built['env'] if built else _course_env(env_name, kwargs)
    row_names = policy_names(env, low, single, names)
    if cached:
      res = _named_as_now(res, row_names[:len(low)])
    by_layout.append(res)
    course = env.course
    reached = reached_blocks(res, course) if hasattr(course, 'region_spans') else {}
    paired = paired_against(res, LEARNED)
    for name, r in res.items():
      rows.append({'course_seed': cs, 'policy': name, **r.summary(),
                   **({'reached': reached[name]} if reached else {}),
                   **({'paired_learned_minus': paired[name]} if name in paired else {})})
    if reached:
      write_episode_ends(course, res, row_names, out / f'episode_ends_layout{cs}.png',
                         decorate=env.draw_scene)
    print(f'layout {cs}: ' + ', '.join(
        f'{name} {100 * r.success.mean():.1f}% / {r.returns.mean():.1f}' for name, r in res.items()))
    # A layout takes minutes on a CPU: what is done is on disk before the next starts.
    (out / SWEEP_SETTINGS).write_text(settings)
    pooled = _write_layouts(out, rows, by_layout, course_seeds[:len(by_layout)],
                            env_name, episodes)
  return {'rows': rows, 'paired_pooled': pooled}


def _named_as_now(results: dict, low_names: Sequence[str]) -> dict:
  """Read-back results with each 'NAME alone' row named as `build` names it now
  (`policy_names`), in order: the cache's key holds the policies, not the names
  they were given, and the naming of a lone policy has changed before."""
  alone = [k for k in results if k.endswith(' alone')]
  if len(alone) != len(low_names):  # a --policies subset: the names keep theirs
    return results
  now = dict(zip(alone, (f'{n} alone' for n in low_names)))
  return {now.get(k, k): dataclasses.replace(r, name=now.get(k, k)) for k, r in results.items()}


def _course_env(env_name: str, env_kwargs: dict):
  """The env alone, for a layout's maps where no policy need run."""
  return envs.make(env_name, **env_kwargs)


def _layout_course(env_name: str, env_kwargs: dict) -> str | None:
  """The course whose layouts `sweep_layouts` plays as data in env `env_name`, or None
  where the env's layouts are not data (then each compiles on its own)."""
  if env_name not in {s.name for s in envs.registered_envs()}:
    return None
  spec = envs.spec(env_name)
  return env_kwargs.get('course', spec.kwargs.get('course')) if spec.layouts_as_data else None


def _write_layouts(out: Path, rows: list[dict], by_layout: list[dict],
                   course_seeds: list[int], env_name: str, episodes: int) -> dict:
  """sweep_layouts.{json,md,png} (and sweep_layouts_paired.json) for the layouts so
  far; returns the learned row's lead over each other row pooled over them."""
  # Every layout's rows play the same episodes, so the learned row's lead pools over
  # layouts episode by episode too.
  pooled = paired_against({name: concat_results([res[name] for res in by_layout])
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
  plot_layouts(rows, env_name, episodes, out / 'sweep_layouts.png', pooled)


SWEEP_SETTINGS = 'sweep_layouts_settings.json'


def _sweep_settings(env_name, prints, env_kwargs, n_steps, episodes, seed, policies) -> dict:
  """A layout sweep's `results_key` without the layout (`env_kwargs` lack the course
  seed) or the device count (which leaves the episodes as they are), as a dict."""
  key = json.loads(results_key(env_name, prints, env_kwargs, n_steps, episodes, seed, policies))
  key.pop('devices')
  return key


def check_same_settings(run_dirs: Sequence[str]) -> dict | None:
  """The settings every run in `run_dirs` recorded (None if one recorded none: a sweep
  older than the record, which is noted, not refused); ConfigError where two differ."""
  settings = {}
  for d in run_dirs:
    path = Path(d) / SWEEP_SETTINGS
    try:
      settings[d] = json.loads(path.read_text())
    except FileNotFoundError:
      print(f'note: {d} records no {SWEEP_SETTINGS} (an older sweep): not checked against '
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
  pooled paired differences come from each layout's own (`pool_paired`), so runs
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
  settings = check_same_settings(run_dirs)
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
  pooled = ({n: pool_paired([r['paired_learned_minus'] for r in rows if r['policy'] == n])
             for n in names if n != LEARNED} if LEARNED in names else {})
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  _write_layout_files(out, rows, pooled, seeds, env_name, episodes.pop())
  if settings is not None:
    (out / SWEEP_SETTINGS).write_text(json.dumps(settings, indent=1))
  else:  # unchecked: no record, not even an earlier combination's
    (out / SWEEP_SETTINGS).unlink(missing_ok=True)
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


def sweep_n(env_name: str, low: Sequence[str], meta_dir: str | None, out_dir: str,
            n_values: Sequence[int], episodes: int = 256, seed: int = 0,
            env_kwargs: dict | None = None,
            policies: Sequence[str] | None = None) -> dict[str, Any]:
  """Success and reward of the learned and hand-crafted meta-policies against N.

  The learned meta-policy was trained at one N; at other N it is the same network
  deciding more or less often (the paper never studies N). The region switcher and,
  where the env has one, the sight switcher do not depend on N's meaning (the
  look-ahead's distance does, and is left out). Every N and every selector run in
  one compiled sweep (`make_n_sweep`). Each N's episodes go to
  sweep_n/n{N}.npz: run again into the same `out_dir` with the same policies and
  settings (the same N values), they are read back, not evaluated again (and no
  policy is loaded).
  """
  spec = read_meta_spec(meta_dir) if meta_dir else None
  env_kwargs = eval_env_kwargs(spec, env_kwargs)
  meta_n = int(spec.n_steps if spec else max(n_values))
  check_sweep_policies(policies)
  out = Path(out_dir)
  prints = fingerprints(low, meta_dir, None)
  key = results_key(env_name, prints, env_kwargs, meta_n, episodes, seed, policies,
                     n_values=[int(n) for n in n_values])
  caches = {n: out / 'sweep_n' / f'n{n}.npz' for n in n_values}
  res = {n: load_results(path, key) for n, path in caches.items()}
  if all(r is not None for r in res.values()):
    print(f'N sweep: evaluated before with the same policies and settings ({out / "sweep_n"}/); '
          'not again')
  else:  # only now the policies are loaded: read back, the sweep needs none of them
    t0 = time.perf_counter()
    meta, selectors, _ = build(env_name, low, meta_n, meta_dir, None, env_kwargs)
    keep = {k: v for k, v in keep_policies(selectors, policies).items() if k in N_FREE}
    res = make_n_sweep(meta, keep, n_values, episodes)(jax.random.PRNGKey(seed))
    print(f'N sweep ({len(n_values)} values x {len(keep)} selectors x {episodes} episodes, '
          f'one compilation): {time.perf_counter() - t0:.1f} s')
    for n, path in caches.items():
      save_results(path, key, res[n])
  rows = []
  for n, by_name in res.items():
    paired = paired_against(by_name, LEARNED)  # within one N: the same episodes
    rows += [{'n_steps': n, 'policy': name, **r.summary(),
              **({'paired_learned_minus': paired[name]} if name in paired else {})}
             for name, r in by_name.items()]
  out.mkdir(parents=True, exist_ok=True)
  (out / 'sweep_n.json').write_text(json.dumps(rows, indent=1))
  (out / 'sweep_n.md').write_text(format_sweep_n(rows, env_name, episodes) + '\n')
  plot_sweep_n(rows, env_name, episodes, out / 'sweep_n.png')
  return {'rows': rows}
