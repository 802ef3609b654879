"""`mjxnav demo` / `make demo`: the paper's finding on a small course, on a CPU.

1. Draws the short compound course (`course.png`).
2. Loads the shipped policies, trained on a GPU by `mjxnav reproduce --preset gpu`
   (docs/RESULTS.md): pi1 (brick), pi2 (dark), the single policy trained on the
   compound layouts and the meta-policy that sequences the three, none of them on this
   course.
3. Trains a meta-policy over the same three policies here, for a fixed budget of
   meta-steps (the same policy on a slow machine as on a fast one, only later), and
   draws its learning curve (`learning_curve.png`, its training episodes: the table
   is its evaluation).
4. Evaluates, in one jitted sweep, the shipped meta-policy, the one trained here, the
   hand-crafted switchers, the single policy and each policy alone (`table/table.md`,
   with the shipped meta-policy minus every other row, episode by episode).
Meanwhile a second thread writes an episode of the shipped meta-policy with its camera
and the policy it runs (`table/episode.gif`): its compilation, one core's work, runs
beside training's. Prints each stage's wall time. `check_readme` compares the table
with the README's.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import re
import time
from pathlib import Path

import jax

from mjxnav import dqn, evaluation, viz
from mjxnav.app.runs import MetaRun, TableRun, eval_table, train_meta
from mjxnav.app.tools import render_course
from mjxnav.errors import ConfigError
from mjxnav.evaluation import read_meta_spec
from mjxnav.evaluation.stats import rates_agree
from mjxnav.hier import MetaSpec

ASSETS = Path(__file__).resolve().parent.parent / 'assets' / 'turtlebot'
ENV = 'turtlebot-tiny-compound'
SHIPPED_META = ASSETS / 'meta'
SHIPPED_SINGLE = ASSETS / 'single'
TRAINED_HERE = 'meta-policy (trained here)'
EPISODES = 40
# A step budget, not a time limit: the outcome is then the same on a slow machine as on
# a fast one. Parallel Q-learning with a smaller network than the GPU's (the same
# layout: 3 conv + 2 dense), from random starts on the demo course. No evaluations
# during training (the table evaluates it; its policy is the last checkpoint); a
# chunk of 256 meta-steps per point of the learning curve.
META_CONFIG = dqn.DQNConfig(
    algorithm='pqn', discount_mode='smdp', total_steps=2048, num_envs=32, rollout_steps=4,
    epochs=2, minibatches=4, iterations_per_chunk=2, learning_rate=5e-4, max_grad_norm=10.0,
    reward_scale=0.01, epsilon_decay_steps=2048, epsilon_end=0.05, eval_episodes=0,
    conv_features=(16, 32, 32), hidden=128, keep_checkpoints=1)
CURVE_METRICS = ('train/success_rate', 'train/return_mean')


def shipped_policies() -> list[str] | None:
  """Paths of the shipped pi1 and pi2 run directories, or None if absent."""
  dirs = [ASSETS / 'pi1', ASSETS / 'pi2']
  return [str(d) for d in dirs] if all((d / 'checkpoints').is_dir() for d in dirs) else None


def _shipped() -> tuple[list[str], int]:
  """The low-level policies the shipped meta-policy sequences (pi1, pi2 and the single
  policy, as paths from anywhere) and its N."""
  if (shipped_policies() is None or not (SHIPPED_META / 'meta_env.json').exists()
      or not (SHIPPED_SINGLE / 'checkpoints').is_dir()):
    raise ConfigError(f'the shipped policies are missing from {ASSETS} (pi1, pi2, meta, single): '
                      'reinstall mjxnav, or run `mjxnav reproduce --preset gpu`')
  spec = read_meta_spec(SHIPPED_META)
  return [evaluation.resolve_run_dir(d) for d in spec.low], spec.n_steps


def train_here(low: list[str], n_steps: int, out_dir: Path, progress: bool = True):
  """The meta-policy trained here over `low` on `ENV` at N = `n_steps`."""
  spec = MetaSpec(ENV, low=tuple(low), n_steps=n_steps, env_kwargs={'random_start_fraction': 1.0},
                  eval_env_kwargs={'random_start_fraction': 0.0})
  return train_meta(MetaRun(spec, str(out_dir), META_CONFIG, resume=True), progress=progress)


def episode_gif(low: list[str], n_steps: int, path: Path, episodes: int) -> str | None:
  """The shipped meta-policy's first table episode as a GIF (`evaluation.write_episode_video`)."""
  kwargs = evaluation.eval_env_kwargs(read_meta_spec(SHIPPED_META), None)
  return evaluation.write_episode_video(ENV, low, n_steps, str(SHIPPED_META), str(path),
                                        env_kwargs=kwargs, episodes=episodes)


def run(out_dir: str = 'runs/demo', quick: bool = False) -> dict:
  t_start = time.perf_counter()
  out = Path(out_dir)
  out.mkdir(parents=True, exist_ok=True)
  print(f'mjxnav demo on {jax.devices()[0]} -> {out}/', flush=True)
  times = {}

  t0 = time.perf_counter()
  # The map alone (no camera views: they would cost a compilation; the episode GIF
  # shows the camera).
  print(render_course(ENV, {}, str(out / 'course.png'), views=0))
  times['course map'] = time.perf_counter() - t0

  low, n_steps = _shipped()
  print(f'shipped policies: {", ".join(low)}, {SHIPPED_META} (N = {n_steps})')
  episodes = 16 if quick else EPISODES
  (out / 'table').mkdir(exist_ok=True)
  with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
    # XLA compiles on one core and releases the GIL: the GIF's compilation and
    # playing overlap training's. Nothing else draws until it is done (pyplot is not
    # thread-safe).
    gif = None if quick else pool.submit(episode_gif, low, n_steps, out / 'table' / 'episode.gif',
                                         episodes)
    t0 = time.perf_counter()
    res = train_here(low, n_steps, out / 'meta')
    times['training here'] = time.perf_counter() - t0
    print(f'{TRAINED_HERE}: {res.env_steps:,} meta-steps in {times["training here"]:.0f} s')
    gif_path = gif.result() if gif is not None else None
  rows = dqn.read_metrics(out / 'meta')
  print(viz.save_figure(viz.learning_curves([('trained here: training episodes', rows)],
                                            CURVE_METRICS, x_label='meta-steps'),
                        str(out / 'learning_curve.png')))

  t0 = time.perf_counter()
  rec = eval_table(TableRun(ENV, str(out / 'table'), meta=str(SHIPPED_META), low=tuple(low),
                            single=str(SHIPPED_SINGLE), n_steps=n_steps, episodes=episodes,
                            others={TRAINED_HERE: str(out / 'meta')}, video=False))
  times['table'] = time.perf_counter() - t0
  if gif_path:
    rec['files'].append(gif_path)
  wall = time.perf_counter() - t_start
  print('\nstage times: ' + ', '.join(f'{k} {v:.0f} s' for k, v in times.items()) +
        f' (the episode GIF beside training); demo done in {wall:.0f} s')
  print(f'files: {out}/course.png, {out}/learning_curve.png, ' +
        ', '.join(rec['files'][:1] + [f for f in rec['files'] if f.endswith(('.png', '.gif'))]))
  (out / 'timings.json').write_text(json.dumps({**times, 'total': wall}, indent=1))
  return {'wall_s': wall, 'times': times, **rec}


# ------------------------------------------------------------------ the README's table
README_BEGIN, README_END = '<!-- demo table -->', '<!-- /demo table -->'


def readme_rows(text: str) -> dict[str, tuple[float, float, float]]:
  """The README's demo table: row name -> (success %, low, high) as printed."""
  if README_BEGIN not in text or README_END not in text:
    raise ConfigError(f'the README has no demo table between {README_BEGIN} and {README_END}')
  block = text.split(README_BEGIN, 1)[1].split(README_END, 1)[0]
  rows = {}
  for line in block.splitlines():
    m = re.match(r'\|\s*([^|]+?)\s*\|[^|]*\|\s*([\d.]+)% \[([\d.]+), ([\d.]+)\]\s*\|', line)
    if m:
      rows[m.group(1)] = tuple(float(x) for x in m.groups()[1:])
  if not rows:
    raise ConfigError('the README demo table holds no row of the form '
                      '"| name | reward | success% [lo, hi] |"')
  return rows


def check_readme(readme: str | Path, results: str | Path) -> list[str]:
  """What differs between the README's demo table and a demo's results.json: each row
  the README lists must be in the results, and its success rate must not differ from
  the README's at 95% (two samples of the same episode count: the table is not
  bit-stable across jax versions and CPUs, and the row trained in the demo moves with
  its training). Returns the differences, one line each ([] when they agree)."""
  want = readme_rows(Path(readme).read_text())
  got = json.loads(Path(results).read_text())['results']
  problems = []
  for name, (rate, lo, hi) in want.items():
    if name not in got:
      problems.append(f'row {name!r} of the README is not in {results}')
      continue
    p = 100 * got[name]['success_rate']
    if not rates_agree(rate / 100, p / 100, int(got[name]['episodes'])):
      problems.append(f'{name}: {p:.1f}% success here, significantly different from the '
                      f'README\'s {rate}% [{lo}, {hi}]')
  return problems
