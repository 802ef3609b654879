"""The `mjxnav` command line.

Every subcommand validates its input before compiling anything; bad input ends with a
one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys


class _Parser(argparse.ArgumentParser):
  """argparse, but a usage error is one line (no usage block) ending in a pointer to
  --help, like every other mjxnav error."""

  def error(self, message):
    self.exit(2, f'{self.prog}: error: {message} (see `{self.prog} --help`)\n')


def _add_env(p, default=None, required=True):
  p.add_argument('--env', default=default, required=required and default is None,
                 help='environment name (see `mjxnav envs`)')


def _env_options(p, help='override an env config field (repeatable), e.g. --env-set course_seed=3'):
  p.add_argument('--env-set', metavar='KEY=VALUE', action='append', default=[], help=help)


def _eval_env_option(p):
  p.add_argument('--eval-env-set', metavar='KEY=VALUE', action='append', default=[],
                 help='override an env config field for the periodic evaluations only '
                      '(repeatable; on top of --env-set), which pick the best checkpoint: '
                      'e.g. --eval-env-set random_start_fraction=0 keeps the best from the '
                      "course's start")


def _parse_env_overrides(items, flag='--env-set'):
  from mjxnav.errors import ConfigError
  out = {}
  for item in items:
    if '=' not in item:
      raise ConfigError(f'{flag} {item!r} is not KEY=VALUE')
    k, v = item.split('=', 1)
    out[k.strip().replace('-', '_')] = _parse_value(v)
  return out


def _parse_value(v: str):
  """An --env-set value: int, float, true/false, a comma-separated tuple of those
  (e.g. layout_pool=0,3,5), or the string itself."""
  if ',' in v:
    return tuple(_parse_value(p.strip()) for p in v.split(',') if p.strip())
  for conv in (int, float):
    try:
      return conv(v)
    except ValueError:
      continue
  if v.lower() in ('true', 'false'):
    return v.lower() == 'true'
  return v


# ---------------------------------------------------------------- commands
def cmd_envs(args):
  from mjxnav import envs
  specs = envs.registered_envs()
  width = max(len(s.name) for s in specs)
  import importlib.util
  for s in specs:
    module = s.entry_point.split(':')[0]
    missing = '' if importlib.util.find_spec(module) else ' (not in this installation)'
    print(f'{s.name:<{width}}  {s.summary}{missing}')


def cmd_render(args):
  import jax
  import numpy as np
  import mjxnav
  from mjxnav import viz
  from mjxnav.envs import base
  env = mjxnav.make(args.env, **_parse_env_overrides(args.env_set))
  if not hasattr(env, 'course') or not hasattr(env.course, 'draw'):
    from mjxnav.errors import ConfigError
    raise ConfigError(f'env {args.env!r} has no course map to draw; pick a turtlebot-* '
                      'or hexapod-* env (see `mjxnav envs`)')
  course = env.course
  frames = []
  renderer = getattr(env, 'renderer', None)
  if hasattr(course, 'start_pose'):   # maze courses of cells (Turtlebot)
    cells = np.linspace(0, max(course.n - 2, 0), max(args.views, 1)).round().astype(int)
    views = [(f'cell {k}', *course.start_pose(int(k))) for k in cells]
  else:                                # straight courses along x (hexapod): keep the yaw
    xs = np.linspace(course.start_x, course.goal_x, max(args.views, 1) + 1)[:-1]
    views = [(f'x = {x:.2f} m', np.array([x, 0.0]), None) for x in xs]
  pose = (*views[0][1], views[0][2] or 0.0)
  gl_missing = False  # said once
  if renderer is not None and args.views > 0:
    render = jax.jit(renderer.render)
    make = jax.jit(env.make_data)
    reset = jax.jit(env.reset)
    state = reset(jax.random.PRNGKey(args.seed))
    qpos0 = np.asarray(state.pipeline_state.qpos)
    camera = env.mj_model.camera(renderer.camera_id).name
    for label, xy, yaw in views:
      qpos = qpos0.copy()
      qpos[:2] = xy
      if yaw is not None:
        qpos[3:7] = np.asarray(base.quat_mul(base.yaw_quat(np.float32(yaw)),
                                             np.asarray(env._quat0)))
      data = make(np.asarray(qpos, np.float32))
      rgb, _ = render(data)
      frames.append((f'{label}: mjxnav', np.asarray(rgb)))
      if args.mujoco:
        ref = viz.mujoco_camera_image(env.mj_model, qpos, camera, rgb.shape[1], rgb.shape[0])
        if ref is not None:
          frames.append((f'{label}: mujoco.Renderer', ref))
        elif not gl_missing:
          gl_missing = True
          print('mujoco.Renderer is unavailable here (no OpenGL: install libosmesa6, or set '
                'MUJOCO_GL); drawing mjxnav\'s views only', file=sys.stderr)
  fig = viz.course_figure(course, title=f'{args.env}', frames=frames, pose=pose)
  print(viz.save_figure(fig, args.out))


def _train_overrides(args):
  out = []
  if args.steps is not None:
    out.append(f'total_steps={args.steps}')
  if args.num_envs is not None:
    out.append(f'num_envs={args.num_envs}')
  if getattr(args, 'seed', None) is not None:
    out.append(f'seed={args.seed}')
  return out + list(args.set)


def _maybe_distributed(args):
  """jax.distributed.initialize, first of all, for --distributed or JAX_* variables."""
  from mjxnav import distributed
  if args.distributed or distributed.requested_by_env():
    distributed.initialize()


def cmd_train(args):
  _maybe_distributed(args)
  from mjxnav import envs, runner
  envs.spec(args.env)  # unknown names fail before anything compiles
  env_kwargs = _parse_env_overrides(args.env_set)
  eval_kwargs = _parse_env_overrides(args.eval_env_set, '--eval-env-set')
  res = runner.train(args.env, out_dir=args.out, resume=args.resume,
                     overrides=_train_overrides(args), env_kwargs=env_kwargs,
                     progress=not args.no_progress, time_limit_s=_time_limit(args),
                     log=_log, eval_env_kwargs=eval_kwargs)
  _report_training(res)


def _log(msg):
  print(msg, flush=True)


def _positive(name, value):
  if value is not None and value < 1:
    from mjxnav.errors import ConfigError
    raise ConfigError(f'{name} must be >= 1, got {value}')


def _time_limit(args):
  if args.time_limit is None:
    return None
  if args.time_limit <= 0:
    from mjxnav.errors import ConfigError
    raise ConfigError(f'--time-limit must be > 0 minutes, got {args.time_limit}')
  return 60.0 * args.time_limit


def _report_training(res):
  ev = res.last_eval or {}
  print(f'trained {res.env_steps:,} env steps, {res.updates:,} updates'
        + (' (interrupted; resume with --resume)' if res.interrupted else ''))
  if ev:
    print(f"last eval: return {ev['return_mean']:.1f} +- {ev['return_std']:.1f}, "
          f"success {100 * ev['success_rate']:.1f}%")
  if res.best:
    print(f"best eval: success {100 * res.best['success_rate']:.1f}%, return "
          f"{res.best['return_mean']:.1f} at {res.best['env_steps']:,} env steps")
  print(f'checkpoints and logs: {res.out_dir}')


def cmd_plot(args):
  import os
  from mjxnav import runner, viz
  from mjxnav.errors import ConfigError
  labels = args.labels or [os.path.basename(os.path.normpath(r)) for r in args.runs]
  if len(labels) != len(args.runs):
    raise ConfigError(f'--labels gives {len(labels)} labels for {len(args.runs)} runs')
  runs = [(label, runner.read_metrics(r)) for label, r in zip(labels, args.runs)]
  empty = [r for r, (_, rows) in zip(args.runs, runs) if not rows]
  if empty:
    raise ConfigError(f'{", ".join(empty)}: metrics.jsonl holds no complete row yet '
                      '(training logs one per chunk of iterations)')
  metrics = args.metrics or list(viz.CURVE_METRICS)
  known = set().union(*(set(row) for _, rows in runs for row in rows))
  missing = [m for m in metrics if m not in known]
  if missing:
    raise ConfigError(f'no run logged {", ".join(missing)}; keys in these runs: '
                      f'{", ".join(sorted(k for k in known if "/" in k))}')
  print(viz.save_figure(viz.learning_curves(runs, metrics), args.out))
  return 0


def cmd_eval(args):
  import json
  from mjxnav import envs, runner
  envs.spec(args.env)
  res = runner.evaluate_policy(args.env, args.policy, num_episodes=args.episodes,
                               seed=args.seed, env_kwargs=_parse_env_overrides(args.env_set))
  if args.json:
    print(json.dumps(res, indent=1))
  else:
    print(f"{args.env}, {args.episodes} episodes: return {res['return_mean']:.1f} +- "
          f"{res['return_std']:.1f} (std), success {100 * res['success_rate']:.1f}%, "
          f"collisions {100 * res['collision_rate']:.1f}%, mean length "
          f"{res['length_mean']:.0f} steps")


def cmd_train_meta(args):
  _maybe_distributed(args)
  import json
  from pathlib import Path
  from mjxnav import envs, evaluation, hier, runner
  envs.spec(args.env)
  _positive('--n-steps', args.n_steps)
  env_kwargs = _parse_env_overrides(args.env_set)
  eval_kwargs = _parse_env_overrides(args.eval_env_set, '--eval-env-set')
  meta = hier.build_meta_env(args.env, args.low, args.n_steps, env_kwargs)
  eval_meta = hier.rebuild_meta_env(meta, eval_kwargs) if eval_kwargs else None
  meta.spec['eval_env_kwargs'] = eval_kwargs
  out = Path(args.out)
  spec_path = out / 'meta_env.json'
  if args.resume and spec_path.exists():
    saved = evaluation.read_meta_spec(out)
    if saved['low'] != list(args.low) or saved['n_steps'] != args.n_steps:
      from mjxnav.errors import ConfigError
      raise ConfigError(f'{out} was trained with --low {" ".join(saved["low"])} '
                        f'--n-steps {saved["n_steps"]}; resume with the same')
    runner.check_same_env_options(out, saved, meta.spec)
  overrides = [f'discount_mode={args.discount}'] + _train_overrides(args)
  # Also written first, so that a run killed mid-way (SIGKILL, a second Ctrl-C) can
  # still be evaluated and resumed; an existing one stays until training succeeds.
  if not spec_path.exists():
    out.mkdir(parents=True, exist_ok=True)
    spec_path.write_text(json.dumps(meta.spec, indent=1))
  res = runner.train(meta, out_dir=out, resume=args.resume, overrides=overrides,
                     progress=not args.no_progress, time_limit_s=_time_limit(args),
                     log=_log, eval_env=eval_meta)
  spec_path.write_text(json.dumps(meta.spec, indent=1))
  _report_training(res)


def cmd_eval_table(args):
  from mjxnav import envs, evaluation
  envs.spec(args.env)
  _positive('--n-steps', args.n_steps)
  _positive('--episodes', args.episodes)
  _positive('--table-episodes', args.table_episodes)
  if args.sweep_episodes is not None:
    _positive('--sweep-episodes', args.sweep_episodes)
  sweep_episodes = args.sweep_episodes or min(args.episodes, 512)
  for n in args.sweep_n or ():
    _positive('--sweep-n values', n)
  if args.course_seeds:  # checked before the table runs, not after
    evaluation.check_course_seeds(args.course_seeds, '--course-seeds')
    if not envs.spec(args.env).layouts_as_data:
      # Does the env have layouts at all? (The hexapod's course has none.) Its config
      # says so before any model is built; the Turtlebot's layouts are data.
      envs.make(args.env, **{**_parse_env_overrides(args.env_set),
                             'course_seed': args.course_seeds[0]})
  if args.sweep_n:
    evaluation.check_sweep_policies(args.policies)
  low = args.low
  if not low and args.meta:
    low = evaluation.read_meta_spec(args.meta)['low']
  if not low:
    from mjxnav.errors import ConfigError
    raise ConfigError('give --low policies (or --meta with a train-meta run)')
  env_kwargs = _parse_env_overrides(args.env_set) or None
  rec = evaluation.eval_table(args.env, low, args.meta, args.out, n_steps=args.n_steps,
                        single=args.single, episodes=args.episodes,
                        table_episodes=args.table_episodes, seed=args.seed,
                        env_kwargs=env_kwargs, video=not args.no_video,
                        policies=args.policies)
  if args.sweep_n:
    evaluation.sweep_n(args.env, low, args.meta, args.out, args.sweep_n,
                       episodes=sweep_episodes, seed=args.seed, env_kwargs=env_kwargs,
                       policies=args.policies)
  if args.course_seeds:
    evaluation.sweep_layouts(args.env, low, args.meta, args.out, args.course_seeds,
                             single=args.single, episodes=sweep_episodes,
                             seed=args.seed, env_kwargs=env_kwargs, n_steps=args.n_steps,
                             policies=args.policies)
  written = [os.path.basename(f) for f in rec['files']] + (['sweep_n.md', 'sweep_n.png'] if args.sweep_n else [])
  written += ['sweep_layouts.md', 'sweep_layouts.png'] if args.course_seeds else []
  print(f'wrote {args.out}/: {", ".join(written)}')


def cmd_combine_layouts(args):
  from mjxnav import evaluation
  if args.env:
    from mjxnav import envs
    envs.spec(args.env)
  got = evaluation.combine_layouts(args.out, args.runs, args.env)
  seeds = sorted({r['course_seed'] for r in got['rows']})
  print(f'{len(seeds)} layouts ({", ".join(map(str, seeds))}) from {len(args.runs)} runs; '
        f'wrote {args.out}/: sweep_layouts.md, .json, .png')


def cmd_bench(args):
  from mjxnav import bench, envs
  for name in args.env:
    envs.spec(name)
  bad = sorted(set(args.sections) - set(bench.SECTIONS))
  if bad:
    from mjxnav.errors import ConfigError
    raise ConfigError(f'unknown bench section(s) {", ".join(bad)}; known: {", ".join(bench.SECTIONS)}')
  if any(n < 1 for n in args.num_envs):
    from mjxnav.errors import ConfigError
    raise ConfigError('--num-envs values must be >= 1')
  rows = bench.run(args.env, args.num_envs, args.sections, args.json, args.set, args.n_steps,
                   env_kwargs=_parse_env_overrides(args.env_set))
  print()
  bench.print_table(rows)


def cmd_check_model(args):
  import time
  from mjxnav.envs import base
  from mjxnav.errors import ConfigError, ModelError
  if args.steps < 0:
    raise ConfigError(f'--steps must be >= 0, got {args.steps}')
  m = base.load_model(args.mjcf)
  try:
    mx = base.put_model(m)
  except ModelError as e:
    raise ModelError(f'{args.mjcf}: {e}') from None
  line = (f'{args.mjcf}: {m.nbody - 1} bodies, {m.ngeom} geoms, {m.nu} actuators, '
          f'timestep {m.opt.timestep:g} s; MJX can simulate it')
  if args.steps:
    t0 = time.perf_counter()
    bad = base.first_fault(mx, args.steps)
    if bad is not None:
      raise ModelError(f'{args.mjcf}: the MJX state blew up (non-finite, or |qvel| > '
                       f'{base.MAX_FINITE_QVEL:g}) at physics step {bad} of {args.steps} from '
                       'qpos0 with zero controls; lower the timestep or stiff gains')
    line += (f'; stays finite for {args.steps} steps from qpos0 with zero controls '
             f'({time.perf_counter() - t0:.1f} s)')
  print(line)


def cmd_demo(args):
  from mjxnav import demo
  demo.run(out_dir=args.out, quick=args.quick)


def _distributed_option(p):
  p.add_argument('--distributed', action='store_true',
                 help='one of several processes (hosts): jax.distributed.initialize from '
                      'JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID (or the '
                      'cluster: SLURM, Open MPI); implied when those variables ask for >1 '
                      'process. See docs/SCALING.md')


def build_parser() -> argparse.ArgumentParser:
  p = _Parser(
      prog='mjxnav',
      description='Learn and sequence robot behaviours for visual navigation with '
                  'MuJoCo MJX and JAX. Every heavy step runs on the accelerator.')
  p.add_argument('--version', action='version', version='mjxnav 0.1.0')
  sub = p.add_subparsers(dest='command', metavar='COMMAND')

  s = sub.add_parser('envs', help='list the registered environments')
  s.set_defaults(fn=cmd_envs)

  s = sub.add_parser('render', help='write a course map with camera views to a PNG',
                     description='Top-down map of the course (regions, walls, start, '
                                 'goal) with what the robot\'s camera sees at a few '
                                 'points along the path, beside MuJoCo\'s own renderer.')
  _add_env(s)
  _env_options(s)
  s.add_argument('--out', required=True, help='output PNG path')
  s.add_argument('--views', type=int, default=3, help='camera views along the path (0: map only)')
  s.add_argument('--seed', type=int, default=0, help='PRNG seed of the reset')
  s.add_argument('--no-mujoco', dest='mujoco', action='store_false',
                 help='skip the side-by-side with mujoco.Renderer (needs OpenGL)')
  s.set_defaults(fn=cmd_render)

  s = sub.add_parser('train', help='train a DQN policy on an env (low-level behaviour)',
                     description='Double dueling DQN, thousands of envs in parallel, '
                                 'everything on the accelerator. Ctrl-C saves and exits; '
                                 '--resume continues.')
  _add_env(s)
  _env_options(s)
  _eval_env_option(s)
  s.add_argument('--out', required=True, help='run directory (checkpoints, metrics.jsonl, tb/)')
  s.add_argument('--steps', type=int, help='total env steps (default: DQNConfig.total_steps)')
  s.add_argument('--num-envs', type=int, help='parallel envs')
  s.add_argument('--seed', type=int, help='PRNG seed')
  s.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='override a DQNConfig field (repeatable), e.g. --set learning_rate=1e-4')
  s.add_argument('--resume', action='store_true', help='continue from the last checkpoint in --out')
  s.add_argument('--time-limit', type=float, metavar='MINUTES',
                 help='stop, evaluate and save after this much wall time (resume later)')
  s.add_argument('--no-progress', action='store_true', help='no progress bar')
  _distributed_option(s)
  s.set_defaults(fn=cmd_train)

  s = sub.add_parser('eval', help='evaluate a trained policy (greedy) over many episodes')
  _add_env(s)
  _env_options(s)
  s.add_argument('--policy', required=True, help='run directory of a trained policy')
  s.add_argument('--episodes', type=int, default=256, help='episodes (all in parallel)')
  s.add_argument('--seed', type=int, default=0)
  s.add_argument('--json', action='store_true', help='print JSON')
  s.set_defaults(fn=cmd_eval)

  s = sub.add_parser('train-meta', help='train a meta-policy that sequences low-level policies',
                     description='The meta-policy (the same DQN) picks one of the --low '
                                 'policies from the camera image and runs it for N steps.')
  _add_env(s)
  _env_options(s)
  _eval_env_option(s)
  s.add_argument('--low', nargs='+', required=True,
                 help='low-level policies: DQN run directories, or names the env offers '
                      '(hexapod gaits: fast high; turtlebot-dynamic: drive yield)')
  s.add_argument('--n-steps', type=int, default=10, help='N, low-level steps per meta-step')
  s.add_argument('--discount', choices=('smdp', 'step'), default='smdp',
                 help='smdp: gamma**(steps run) per meta-step; step: gamma')
  s.add_argument('--out', required=True, help='run directory')
  s.add_argument('--steps', type=int, help='total meta-steps (per env, summed over envs)')
  s.add_argument('--num-envs', type=int, help='parallel envs')
  s.add_argument('--seed', type=int, help='PRNG seed')
  s.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='override a DQNConfig field (repeatable)')
  s.add_argument('--resume', action='store_true')
  s.add_argument('--time-limit', type=float, metavar='MINUTES',
                 help='stop, evaluate and save after this much wall time')
  s.add_argument('--no-progress', action='store_true')
  _distributed_option(s)
  s.set_defaults(fn=cmd_train_meta)

  s = sub.add_parser('eval-table', help="the paper's table: meta-policy vs hand-crafted vs single policies",
                     description='Evaluates the learned meta-policy, the hand-crafted '
                                 'switcher (the region label, or the env\'s own, e.g. '
                                 'yield-on-threat; on Turtlebot courses also the label one '
                                 'meta-step ahead), a single policy trained on the compound '
                                 'course and each low-level policy alone, in one jitted '
                                 'sweep. Writes table.md, results.json, episodes.npz (each '
                                 'episode\'s outcome), activation_map.png, '
                                 'an episode video and, on Turtlebot courses, '
                                 'episode_ends.png (how far along the course each policy\'s '
                                 'episodes got, and where they ended) with its table of '
                                 'blocks reached in table.md. Where the learned '
                                 'meta-policy is a row, table.md also gives it minus '
                                 'each other row, episode by episode, with 95% '
                                 'intervals (all rows play the same episodes). Run '
                                 'again into the same --out with the same policies and '
                                 'settings, what was evaluated before (the table\'s '
                                 'episodes.npz, sweep_n/, layouts/) is read back, not '
                                 'evaluated again.')
  _add_env(s)
  _env_options(s, help="override an env config field (repeatable), on top of the --meta "
                       "run's training options (less its random starts and layout pool), "
                       'e.g. --env-set course_seed=3')
  s.add_argument('--meta', help='train-meta run directory (the learned meta-policy)')
  s.add_argument('--low', nargs='+', help='low-level policies (default: those of --meta)')
  s.add_argument('--single', help='a low-level policy trained directly on the compound course')
  s.add_argument('--n-steps', type=int, help='N (default: the meta-policy\'s)')
  s.add_argument('--episodes', type=int, default=1000, help='parallel episodes per policy')
  s.add_argument('--table-episodes', type=int, default=10, help="episodes in the paper's column")
  s.add_argument('--seed', type=int, default=0)
  s.add_argument('--sweep-episodes', type=int, metavar='E',
                 help='episodes per selector at each N of --sweep-n and on each layout of '
                      '--course-seeds (default: --episodes, at most 512)')
  s.add_argument('--sweep-n', type=int, nargs='+', metavar='N', help='also sweep the meta-step length: sweep_n.md, .json and .png, '
                      'with the learned row minus each other row at each N')
  s.add_argument('--course-seeds', type=int, nargs='+', metavar='S',
                 help='also evaluate every selector on these layouts of the course '
                      '(course_seed; e.g. layouts no policy trained on): '
                      'sweep_layouts.md, .json and .png, with the learned row minus each '
                      'other row per layout, over all their episodes, and with the layouts '
                      'as the samples (sweep_layouts_paired.json); run again into the same '
                      '--out (interrupted, or with more layouts), a layout evaluated before '
                      'with the same policies and settings is read back from layouts/; runs '
                      'over different layouts combine with `mjxnav combine-layouts`. '
                      'Turtlebot layouts share one compilation (each built at its '
                      "course's standard size: env option layout_pad)")
  s.add_argument('--policies', nargs='+', metavar='NAME',
                 help='only these rows (fewer is faster; each plays the episodes it plays in '
                      'the full table): learned, region, ahead, sight, single, and each '
                      'low-level policy by name (pi1, pi2, ...)')
  s.add_argument('--no-video', action='store_true')
  s.add_argument('--out', required=True, help='output directory')
  s.set_defaults(fn=cmd_eval_table)

  s = sub.add_parser('combine-layouts', help='one layout table from several eval-table --course-seeds runs',
                     description='Tabulates the layouts of several `eval-table --course-seeds` '
                                 'runs together (e.g. one process or machine per set of '
                                 'layouts): the files a single run over all their layouts '
                                 'writes (sweep_layouts.md, .json, .png and '
                                 'sweep_layouts_paired.json), except the episode-ends plots. '
                                 'The runs must have swept the same selectors, policies, env '
                                 'options, N, --episodes and --seed (each run records them in '
                                 'sweep_layouts_settings.json); a layout in two runs counts '
                                 'once, from the later run.')
  s.add_argument('runs', nargs='+', metavar='RUN_DIR', help='the --out directories of the runs')
  s.add_argument('--env', help='environment name for the table\'s title (default: the runs\' own)')
  s.add_argument('--out', required=True, help='output directory')
  s.set_defaults(fn=cmd_combine_layouts)

  s = sub.add_parser('plot', help='learning curves of training runs to a PNG',
                     description='Plots metrics.jsonl of one or more `train` / '
                                 '`train-meta` run directories against env steps: '
                                 'greedy evaluation success and return, training return '
                                 'and loss by default.')
  s.add_argument('runs', nargs='+', metavar='RUN', help='run directories')
  s.add_argument('--labels', nargs='+', help='legend labels (default: the directory names)')
  s.add_argument('--metrics', nargs='+', metavar='KEY',
                 help='metrics.jsonl keys to plot (default: eval/success_rate '
                      'eval/return_mean train/return_mean train/loss)')
  s.add_argument('--out', required=True, help='output PNG path')
  s.set_defaults(fn=cmd_plot)

  s = sub.add_parser('bench', help='benchmarks: physics, env+camera, renderer vs mjx.ray, training, meta-step',
                     description='Times each section on the same machine and scene and '
                                 'prints a table (and --json). See mjxnav/bench.py.')
  s.add_argument('--env', nargs='+', default=['turtlebot-compound'], help='envs to benchmark')
  s.add_argument('--num-envs', type=int, nargs='+', default=[8, 32, 128], help='batch sizes')
  s.add_argument('--sections', nargs='+', default=['physics', 'render', 'meta', 'train'],
                 help='physics (with env), render, meta, train')
  s.add_argument('--n-steps', type=int, default=10, help='N of the meta-step section')
  s.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='DQNConfig overrides of the train section')
  s.add_argument('--json', help='write the rows as JSON here')
  _env_options(s)
  s.set_defaults(fn=cmd_bench)

  s = sub.add_parser('check-model', help='check that MJX can load and simulate an MJCF file',
                     description='Loads the MJCF, puts it on MJX (naming any geom pair '
                                 'whose collisions MJX lacks) and simulates --steps '
                                 'physics steps from qpos0, checking the state stays finite.')
  s.add_argument('mjcf', help='path of the MJCF (.xml) file')
  s.add_argument('--steps', type=int, default=100, help='physics steps to simulate (0: none)')
  s.set_defaults(fn=cmd_check_model)

  s = sub.add_parser('demo', help='the main job on a small built-in default (CPU is fine)')
  s.add_argument('--out', default='runs/demo', help='output directory')
  s.add_argument('--quick', action='store_true', help='an even smaller run (smoke test)')
  s.set_defaults(fn=cmd_demo)
  return p


def main(argv=None) -> int:
  parser = build_parser()
  try:
    args = parser.parse_args(argv)
  except SystemExit as e:  # usage errors (2), --help and --version (0)
    return e.code if isinstance(e.code, int) else 2
  if not getattr(args, 'fn', None):
    parser.print_help()
    return 0
  from mjxnav.errors import MjxnavError
  try:
    args.fn(args)
  except MjxnavError as e:
    print(f'mjxnav {args.command}: error: {" ".join(str(e).split())}', file=sys.stderr)
    return 2
  except OSError as e:  # unwritable --out, disk full, ...: the user's to fix
    what = f'{e.strerror}: {e.filename}' if e.strerror and e.filename else str(e)
    print(f'mjxnav {args.command}: error: {what}', file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    print(f'mjxnav {args.command}: interrupted', file=sys.stderr)
    return 130
  return 0


if __name__ == '__main__':
  sys.exit(main())
