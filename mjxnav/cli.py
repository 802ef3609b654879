"""The `mjxnav` command line: strings in, typed configs out, then `mjxnav.app`.

Every flag is checked where it is declared (its argparse `type`: an integer >= 1, a
finite number > 0, an output path of a known format...), and every command checks
what it can before it compiles anything; bad input ends with a one-line message and
exit status 2, never a traceback.

The application layer (and so jax, mujoco, flax...) is imported once a command runs,
not to parse arguments: `mjxnav --help` and `mjxnav envs` then answer in ~0.1 s
instead of ~5 s (2 CPU cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import os
import sys
from pathlib import Path

from mjxnav import config as config_lib
from mjxnav.errors import ConfigError, MjxnavError

FIGURE_FORMATS = config_lib.FIGURE_FORMATS


class _Parser(argparse.ArgumentParser):
  """argparse, but a usage error is one line (no usage block) ending in a pointer to
  --help, like every other mjxnav error."""

  def error(self, message):
    self.exit(2, f'{self.prog}: error: {message} (see `{self.prog} --help`)\n')


# ------------------------------------------------------------------ flag types
def integer(lo: int):
  """An argparse type: an integer >= `lo` (1e6 is accepted as 1000000)."""
  def parse(text: str) -> int:
    try:
      value = float(text)
    except ValueError:
      value = math.nan
    if not math.isfinite(value) or value != int(value) or value < lo:
      raise argparse.ArgumentTypeError(f'must be an integer >= {lo}, got {text!r}')
    return int(value)
  parse.__name__ = f'integer >= {lo}'
  parse.check = config_lib.Check(ge=lo)  # what it allows, as a config field declares it
  return parse


def number(gt: float):
  """An argparse type: a finite number > `gt`."""
  def parse(text: str) -> float:
    try:
      value = float(text)
    except ValueError:
      value = math.nan
    if not math.isfinite(value) or not value > gt:
      raise argparse.ArgumentTypeError(f'must be a finite number > {gt:g}, got {text!r}')
    return value
  parse.__name__ = f'number > {gt:g}'
  parse.check = config_lib.Check(gt=gt)
  return parse


def out_file(*formats: str):
  """An argparse type: an output path whose extension is one of `formats`."""
  def parse(text: str) -> str:
    try:
      return config_lib.check_out_file(text, formats)
    except ConfigError as e:
      raise argparse.ArgumentTypeError(str(e)) from None
  parse.__name__ = 'output path'
  return parse


def out_dir(text: str) -> str:
  """An argparse type: an output directory (it may exist, but not as a file)."""
  if os.path.exists(text) and not os.path.isdir(text):
    raise argparse.ArgumentTypeError(f'{text!r} exists and is not a directory; choose another')
  return text


COUNT, POSITIVE, SEED = integer(1), integer(1), integer(0)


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


def _train_options(p, steps_help: str):
  p.add_argument('--out', required=True, type=out_dir,
                 help='run directory (checkpoints, metrics.jsonl, tb/)')
  p.add_argument('--steps', type=POSITIVE, help=steps_help)
  p.add_argument('--num-envs', type=POSITIVE, help='parallel envs')
  p.add_argument('--seed', type=SEED, help='PRNG seed')
  p.add_argument('--learner', choices=('dqn', 'pqn'),
                 help="dqn: the paper's double dueling DQN with replay; pqn: parallel "
                      'Q-learning (no replay, no target network; DQNConfig.algorithm)')
  p.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='override a DQNConfig field (repeatable), e.g. --set learning_rate=1e-4')
  p.add_argument('--resume', action='store_true', help='continue from the last checkpoint in --out')
  p.add_argument('--time-limit', type=number(0.0), metavar='MINUTES',
                 help='stop, evaluate and save after this much wall time (resume later)')
  p.add_argument('--no-progress', action='store_true', help='no progress bar')
  p.add_argument('--distributed', action='store_true',
                 help='one of several processes (hosts): jax.distributed.initialize from '
                      'JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID (or the '
                      'cluster: SLURM, Open MPI); implied when those variables ask for >1 '
                      'process. See docs/SCALING.md')


# ------------------------------------------------------------------ string parsing
def parse_env_overrides(items, flag='--env-set') -> dict:
  """`KEY=VALUE` strings as env options: int, float, true/false, a comma-separated
  tuple of those (layout_pool=0,3,5), a range START:STOP of integers
  (layout_pool=1000:1256), or the string itself."""
  out = {}
  for item in items:
    if '=' not in item:
      raise ConfigError(f'{flag} {item!r} is not KEY=VALUE')
    k, v = item.split('=', 1)
    out[k.strip().replace('-', '_')] = _parse_value(v.strip())
  return out


def _parse_value(v: str):
  if ',' in v:
    return tuple(_parse_value(p.strip()) for p in v.split(',') if p.strip())
  if ':' in v:
    a, _, b = v.partition(':')
    if a.strip().isdigit() and b.strip().isdigit():
      return tuple(range(int(a), int(b)))
  for conv in (int, float):
    try:
      return conv(v)
    except ValueError:
      continue
  if v.lower() in ('true', 'false'):
    return v.lower() == 'true'
  return v


def dqn_config(args, base=None, **fields):
  """The DQNConfig of a training command: `base` (or the defaults; or, resuming, the
  run's saved config), the flags (`fields` and --steps, --num-envs, --seed, --learner),
  then --set overrides."""
  from mjxnav import dqn
  from mjxnav.dqn import runner
  if base is None:
    base = (runner.saved_config(args.out) if args.resume else None) or dqn.DQNConfig()
  flags = {'total_steps': args.steps, 'num_envs': args.num_envs, 'seed': args.seed,
           'algorithm': args.learner, **fields}
  cfg = dataclasses.replace(base, **{k: v for k, v in flags.items() if v is not None})
  return config_lib.apply_overrides(cfg, args.set)


def _maybe_distributed(args):
  """jax.distributed.initialize, first of all, for --distributed or JAX_* variables."""
  from mjxnav import distributed
  if args.distributed or distributed.requested_by_env():
    distributed.initialize()


def _log(msg):
  print(msg, flush=True)


# ---------------------------------------------------------------- commands
def cmd_envs(args):
  from mjxnav import envs
  specs = envs.registered_envs()
  width = max(len(s.name) for s in specs)
  for s in specs:
    module = s.entry_point.split(':')[0]
    missing = '' if importlib.util.find_spec(module) else ' (not in this installation)'
    print(f'{s.name:<{width}}  {s.summary}{missing}')


def cmd_render(args):
  from mjxnav import app
  print(app.render_course(args.env, parse_env_overrides(args.env_set), args.out,
                          views=args.views, seed=args.seed, with_mujoco=args.mujoco))


def cmd_train(args):
  _maybe_distributed(args)
  from mjxnav import app
  run = app.LowRun(args.env, args.out, dqn_config(args),
                   env_kwargs=parse_env_overrides(args.env_set),
                   eval_env_kwargs=parse_env_overrides(args.eval_env_set, '--eval-env-set'),
                   resume=args.resume, time_limit_min=args.time_limit)
  _report_training(app.train_low(run, progress=not args.no_progress, log=_log))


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
  from mjxnav import app
  labels = args.labels or [os.path.basename(os.path.normpath(r)) for r in args.runs]
  if len(labels) != len(args.runs):
    raise ConfigError(f'--labels gives {len(labels)} labels for {len(args.runs)} runs')
  print(app.plot_curves(args.runs, labels, args.metrics, args.out))


def cmd_eval(args):
  from mjxnav import app
  res = app.evaluate_policy(args.env, args.policy, parse_env_overrides(args.env_set),
                            episodes=args.episodes, seed=args.seed)
  if args.json:
    print(json.dumps(res, indent=1))
  else:
    print(f"{args.env}, {args.episodes} episodes: return {res['return_mean']:.1f} +- "
          f"{res['return_std']:.1f} (std), success {100 * res['success_rate']:.1f}%, "
          f"collisions {100 * res['collision_rate']:.1f}%, mean length "
          f"{res['length_mean']:.0f} steps")


def cmd_train_meta(args):
  _maybe_distributed(args)
  from mjxnav import app, dqn, hier
  app.check_env(args.env)
  spec = hier.MetaSpec(args.env, low=tuple(args.low), n_steps=args.n_steps,
                       env_kwargs=parse_env_overrides(args.env_set),
                       eval_env_kwargs=parse_env_overrides(args.eval_env_set, '--eval-env-set'))
  base = None if args.resume else dqn.DQNConfig(discount_mode='smdp')
  cfg = dqn_config(args, base, discount_mode=args.discount)
  run = app.MetaRun(spec, args.out, cfg, resume=args.resume, time_limit_min=args.time_limit)
  _report_training(app.train_meta(run, progress=not args.no_progress, log=_log))


def cmd_eval_table(args):
  from mjxnav import app
  run = app.TableRun(args.env, args.out, meta=args.meta, low=tuple(args.low or ()),
                     single=args.single, n_steps=args.n_steps, episodes=args.episodes,
                     table_episodes=args.table_episodes, seed=args.seed,
                     env_kwargs=parse_env_overrides(args.env_set),
                     policies=tuple(args.policies) if args.policies else None,
                     sweep_n=tuple(args.sweep_n or ()), course_seeds=tuple(args.course_seeds or ()),
                     sweep_episodes=args.sweep_episodes, layout_batch=args.layout_batch,
                     video=not args.no_video)
  rec = app.eval_table(run)
  print(f'wrote {args.out}/: {", ".join(os.path.basename(f) for f in rec["files"])}')


def cmd_combine_layouts(args):
  from mjxnav import envs, evaluation
  if args.env:
    envs.spec(args.env)
  got = evaluation.combine_layouts(args.out, args.runs, args.env)
  seeds = sorted({r['course_seed'] for r in got['rows']})
  print(f'{len(seeds)} layouts ({", ".join(map(str, seeds))}) from {len(args.runs)} runs; '
        f'wrote {args.out}/: sweep_layouts.md, .json, .png')


def cmd_bench(args):
  from mjxnav.app import bench
  bad = sorted(set(args.sections) - set(bench.SECTIONS))
  if bad:
    raise ConfigError(f'unknown bench section(s) {", ".join(bad)}; known: {", ".join(bench.SECTIONS)}')
  for name in args.env:
    bench.check_env(name, args.sections, parse_env_overrides(args.env_set))
  configs = bench.learner_configs(args.learners, args.set, args.variant)
  rows = bench.run(args.env, args.num_envs, args.sections, args.json, configs, args.n_steps,
                   env_kwargs=parse_env_overrides(args.env_set))
  print()
  bench.print_table(rows)


def cmd_check_model(args):
  from mjxnav import app
  print(app.check_model(args.mjcf, args.steps))


def cmd_demo(args):
  from mjxnav.app import demo
  rec = demo.run(out_dir=args.out, quick=args.quick)
  if args.check:
    problems = demo.check_readme(args.check, Path(args.out) / 'table' / 'results.json')
    if problems:
      raise ConfigError(f'the demo table differs from {args.check}\'s: ' + '; '.join(problems))
    print(f'the table agrees with {args.check} ({len(rec["results"])} rows)')


def cmd_reproduce(args):
  from mjxnav.app import reproduce
  reproduce.run(args.out, args.preset, stages=args.stages, time_limit_min=args.time_limit,
                stage_minutes=args.stage_minutes, learner=args.learner,
                meta_low=args.meta_low, low_overrides=args.set, meta_overrides=args.meta_set, log=_log,
                progress=not args.no_progress)


# ---------------------------------------------------------------- the parser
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
  s.add_argument('--out', required=True, type=out_file(*FIGURE_FORMATS),
                 help='output image path (.png, .pdf, .svg or .jpg)')
  s.add_argument('--views', type=integer(0), default=3, help='camera views along the path (0: map only)')
  s.add_argument('--seed', type=SEED, default=0, help='PRNG seed of the reset')
  s.add_argument('--no-mujoco', dest='mujoco', action='store_false',
                 help='skip the side-by-side with mujoco.Renderer (needs OpenGL)')
  s.set_defaults(fn=cmd_render)

  s = sub.add_parser('train', help='train a Q-learning policy on an env (low-level behaviour)',
                     description="The paper's double dueling DQN (or parallel Q-learning, "
                                 '--learner pqn), thousands of envs in parallel, everything '
                                 'on the accelerator. Ctrl-C saves and exits; --resume continues.')
  _add_env(s)
  _env_options(s)
  _eval_env_option(s)
  _train_options(s, 'total env steps (default: DQNConfig.total_steps)')
  s.set_defaults(fn=cmd_train)

  s = sub.add_parser('eval', help='evaluate a trained policy (greedy) over many episodes')
  _add_env(s)
  _env_options(s)
  s.add_argument('--policy', required=True, help='run directory of a trained policy')
  s.add_argument('--episodes', type=COUNT, default=256, help='episodes (all in parallel)')
  s.add_argument('--seed', type=SEED, default=0)
  s.add_argument('--json', action='store_true', help='print JSON')
  s.set_defaults(fn=cmd_eval)

  s = sub.add_parser('train-meta', help='train a meta-policy that sequences low-level policies',
                     description='The meta-policy (the same Q-learner) picks one of the --low '
                                 'policies from the camera image and runs it for N steps.')
  _add_env(s)
  _env_options(s)
  _eval_env_option(s)
  s.add_argument('--low', nargs='+', required=True,
                 help='low-level policies: DQN run directories, or names the env offers '
                      '(hexapod gaits: fast high; turtlebot-dynamic: drive yield)')
  s.add_argument('--n-steps', type=POSITIVE, default=10, help='N, low-level steps per meta-step')
  s.add_argument('--discount', choices=('smdp', 'step'), default='smdp',
                 help='smdp: gamma**(steps run) per meta-step; step: gamma')
  _train_options(s, 'total meta-steps (per env, summed over envs)')
  s.set_defaults(fn=cmd_train_meta)

  s = sub.add_parser('eval-table', help="the paper's table: meta-policy vs hand-crafted vs single policies",
                     description='Evaluates the learned meta-policy, the hand-crafted '
                                 'switchers (the region label, or the env\'s own, e.g. '
                                 'yield-on-threat; on Turtlebot courses also the label one '
                                 'meta-step ahead and the switcher by sight), a single '
                                 'policy trained on the compound course and each low-level '
                                 'policy alone, in one jitted sweep. Writes table.md, '
                                 'results.json, episodes.npz (each episode\'s outcome), '
                                 'activation_map.png, an episode video and, on Turtlebot '
                                 'courses, episode_ends.png (how far along the course each '
                                 'policy\'s episodes got, and where they ended) with its '
                                 'table of blocks reached in table.md. Where the learned '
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
  s.add_argument('--n-steps', type=POSITIVE, help='N (default: the meta-policy\'s)')
  s.add_argument('--episodes', type=COUNT, default=1000, help='parallel episodes per policy')
  s.add_argument('--table-episodes', type=COUNT, default=10, help="episodes in the paper's column")
  s.add_argument('--seed', type=SEED, default=0)
  s.add_argument('--sweep-episodes', type=COUNT, metavar='E',
                 help='episodes per selector at each N of --sweep-n and on each layout of '
                      '--course-seeds (default: --episodes, at most 512)')
  s.add_argument('--sweep-n', type=POSITIVE, nargs='+', metavar='N',
                 help='also sweep the meta-step length: sweep_n.md, .json and .png, '
                      'with the learned row minus each other row at each N')
  s.add_argument('--course-seeds', type=SEED, nargs='+', metavar='S',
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
  s.add_argument('--layout-batch', type=COUNT, default=1, metavar='G',
                 help='layouts of --course-seeds played at once, G x --sweep-episodes '
                      'episodes a batch (a GPU wants thousands); another G rounds mjx.step '
                      'differently, so its episodes are another sample')
  s.add_argument('--policies', nargs='+', metavar='NAME',
                 help='only these rows (fewer is faster; each plays the episodes it plays in '
                      'the full table): learned, region, ahead, sight, single, and each '
                      'low-level policy by name (pi1, pi2, ... in --low order; a lone '
                      "--low keeps its run directory's name)")
  s.add_argument('--no-video', action='store_true')
  s.add_argument('--out', required=True, type=out_dir, help='output directory')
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
  s.add_argument('--out', required=True, type=out_dir, help='output directory')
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
  s.add_argument('--out', required=True, type=out_file(*FIGURE_FORMATS),
                 help='output image path (.png, .pdf, .svg or .jpg)')
  s.set_defaults(fn=cmd_plot)

  s = sub.add_parser('bench', help='benchmarks: physics, env+camera, renderer vs mjx.ray, training, meta-step',
                     description='Times each section on the same machine and scene and '
                                 'prints a table (and --json): physics alone, the env step '
                                 'with its camera (ratio to physics), the renderer against '
                                 'per-pixel mjx.ray, the meta-step, and training with each '
                                 'learner of --learners (ratio to the env step of the same '
                                 'run). See mjxnav/app/bench.py.')
  s.add_argument('--env', nargs='+', default=['turtlebot-compound'], help='envs to benchmark')
  s.add_argument('--num-envs', type=POSITIVE, nargs='+', default=[8, 32, 128], help='batch sizes')
  s.add_argument('--sections', nargs='+', default=['physics', 'render', 'meta', 'train'],
                 help='physics (with env), render, meta, train')
  s.add_argument('--learners', nargs='+', choices=('dqn', 'pqn'), default=['dqn', 'pqn'],
                 help="the train section's learners (their reproduction settings)")
  s.add_argument('--n-steps', type=POSITIVE, default=10, help='N of the meta-step section')
  s.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='DQNConfig overrides of the train section (every learner)')
  s.add_argument('--variant', nargs='+', action='append', default=[],
                 metavar=('NAME', 'KEY=VALUE'),
                 help='one more train row, NAME: the first learner with these settings '
                      '(after --set); repeatable, every row timed against the same env step')
  s.add_argument('--json', type=out_file('json'), help='write the rows as JSON here')
  _env_options(s)
  s.set_defaults(fn=cmd_bench)

  s = sub.add_parser('check-model', help='check that MJX can load and simulate an MJCF file',
                     description='Loads the MJCF, puts it on MJX (naming any geom pair '
                                 'whose collisions MJX lacks) and simulates --steps '
                                 'physics steps from qpos0, checking the state stays finite.')
  s.add_argument('mjcf', help='path of the MJCF (.xml) file')
  s.add_argument('--steps', type=integer(0), default=100, help='physics steps to simulate (0: none)')
  s.set_defaults(fn=cmd_check_model)

  s = sub.add_parser('demo', help='the main job on a small built-in default (CPU is fine)')
  s.add_argument('--out', default='runs/demo', type=out_dir, help='output directory')
  s.add_argument('--quick', action='store_true', help='an even smaller run (smoke test)')
  s.add_argument('--check', metavar='README', help="then compare the table with README's "
                 'demo table: no row it lists with a success rate significantly different '
                 '(95 percent, two samples; exit 2 if one is)')
  s.set_defaults(fn=cmd_demo)

  s = sub.add_parser('reproduce', help="the whole Turtlebot table: train pi1, pi2, the single "
                                       'policy and the meta-policy, then evaluate',
                     description='Trains the elementary policies pi1 (brick) and pi2 (dark) '
                                 'across layouts of their courses and evaluates them on '
                                 'held-out layouts of their own courses, trains the single '
                                 'policy and the meta-policy across compound layouts, then '
                                 'writes the table on compound layouts no policy trained on '
                                 '(held-out seeds, fixed) with the N sweep. Each stage shows '
                                 'its progress and time; killed at any point, the same '
                                 'command resumes (finished stages are skipped, a stage '
                                 'in progress continues from its last checkpoint).')
  s.add_argument('--preset', choices=('tiny', 'gpu'), default='tiny',
                 help='tiny: minutes on a CPU (tests; learns little); gpu: the full table '
                      'on one GPU')
  s.add_argument('--stages', nargs='+', choices=('pi1', 'pi2', 'elementary', 'single', 'meta', 'table'),
                 help='only these stages (default: all, in order)')
  s.add_argument('--time-limit', type=number(0.0), metavar='MINUTES',
                 help='stop cleanly after this much wall time (the stage in progress saves); '
                      'the same command goes on from there')
  s.add_argument('--stage-minutes', type=number(0.0), metavar='MINUTES',
                 help="each training stage's time budget, in place of the preset's (the gpu "
                      "preset: 2.2); a stage still ends at its step budget")
  s.add_argument('--learner', choices=('dqn', 'pqn'),
                 help="every stage's learner in place of the preset's (pqn): dqn is the "
                      "paper's double dueling DQN at its GPU settings, for the side-by-side "
                      'comparison (give it its own --out)')
  s.add_argument('--meta-low', nargs='+', choices=('pi1', 'pi2', 'single'), metavar='STAGE',
                 help="the policies the meta-policy sequences, in action order (default: the "
                      "preset's, pi1 pi2 single; pi1 pi2 is the paper's pair)")
  s.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='a learner setting of pi1, pi2 and the single policy (DQNConfig '
                      'field), e.g. --set compute_dtype=bfloat16; repeatable')
  s.add_argument('--meta-set', metavar='KEY=VALUE', action='append', default=[],
                 help="a learner setting of the meta-policy; repeatable")
  s.add_argument('--no-progress', action='store_true', help='no progress bars')
  s.add_argument('--out', required=True, type=out_dir, help='output directory')
  s.set_defaults(fn=cmd_reproduce)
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
