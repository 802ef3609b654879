"""The dynamic-obstacle task end to end: the meta-policy over 'drive' and 'yield' from the
LIDAR, then the table (learned vs hand-crafted vs each behaviour alone) and the video.

    python -m experiments.dynamic_run --out runs/dynamic --preset gpu        # one GPU
    python -m experiments.dynamic_run --out runs/dynamic --preset cpu        # 2 CPU cores, ~25 min
    python -m experiments.dynamic_run --out /tmp/dynamic --preset smoke      # CPU check

Layouts: the reproduction's three disjoint sets (`mjxnav.app.presets`), each layout
with its own obstacles (their cells come from its path): the meta-policy trains on a
layout drawn per episode from TRAIN_SEEDS (random starts), its periodic evaluations
(which keep the best checkpoint) play VAL_SEEDS from the start, and the table's layout
sweep plays HELDOUT_SEEDS, which nothing trains or selects on. `--layouts one` trains
on course seed 0 alone, as the first runs did.

Stages (--stages): meta (`app.train_meta`: the meta DQN on turtlebot-dynamic, obs = 2
stacked 360-ray scans, vector torso; the low-level behaviours are the robot's scripted
'drive' and 'yield', `baselines.named_policies`), table (`app.eval_table`: --episodes per
row from the start cell of course seed 0, table.md, results.json, activation_map.png,
episode video with the LIDAR scan beside the top-down view; then every row on each
held-out layout, sweep_layouts.md with paired intervals over the layouts). Everything
goes under --out:

    OUT/meta/            the meta-policy's run directory (with meta_env.json)
    OUT/table/           table.md, results.json, activation_map.png, episode.mp4 (.gif),
                         sweep_layouts.{md,json,png}
    OUT/timings.json     wall time of each stage (kept across runs), device, env steps

Training resumes from OUT/meta's newest checkpoint (--meta-steps higher to go on).
The same as the CLI:
    mjxnav train-meta --env turtlebot-dynamic --low drive yield --n-steps 2 --out OUT/meta \\
        --env-set random_start_fraction=0.5 --env-set layout_pool=1000:1064 \\
        --eval-env-set layout_pool=900:908 --eval-env-set random_start_fraction=0 --steps ...
    mjxnav eval-table --env turtlebot-dynamic --meta OUT/meta --episodes 1000 --out OUT/table \\
        --course-seeds $(seq 0 23)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax

from mjxnav import app, dqn, hier
from mjxnav.app import presets as protocol
from mjxnav.cli import parse_env_overrides
from mjxnav.config import apply_overrides

ENV = 'turtlebot-dynamic'
LOW = ('drive', 'yield')


@dataclasses.dataclass(frozen=True)
class Preset:
  """A preset's learner (`total_steps` counts meta-steps), N, eval-table episodes per
  row (and per row and held-out layout) and the training's wall-time cap."""
  config: dqn.DQNConfig
  n_steps: int
  episodes: int
  minutes: float
  sweep_episodes: int = 64


PRESETS = {
    # CPU smoke test of the whole pipeline (a few minutes on 2 cores; learns little).
    'smoke': Preset(dqn.DQNConfig(
        total_steps=8_192, num_envs=64, discount_mode='smdp', burn_in=1024,
        replay_size=16384, batch_size=64, updates_per_iteration=1, iterations_per_chunk=32,
        target_update_period=100, learning_rate=0.0005, epsilon_decay_steps=4096,
        eval_every=8192, eval_episodes=16), n_steps=2, episodes=32, minutes=10.0,
        sweep_episodes=8),
    # 2 CPU cores, ~15 minutes of training (LIDAR obs and scripted behaviours: no camera,
    # no low-level networks, so a CPU trains the meta-policy for real).
    'cpu': Preset(dqn.DQNConfig(
        total_steps=150_000, num_envs=64, discount_mode='smdp', burn_in=2048,
        replay_size=100_000, batch_size=64, updates_per_iteration=1, iterations_per_chunk=50,
        target_update_period=500, learning_rate=0.0003, epsilon_decay_steps=40_000,
        eval_every=25_000, eval_episodes=32), n_steps=2, episodes=128, minutes=15.0),
    # One GPU, 6.2 minutes of training (--minutes caps it): ~16M meta-steps on an H200,
    # 8 updates of 512 per iteration of 2,048 envs (each transition sampled twice, as on
    # the CPU).
    'gpu': Preset(dqn.DQNConfig(
        total_steps=20_000_000, num_envs=2048, discount_mode='smdp', burn_in=50_000,
        replay_size=1_000_000, batch_size=512, updates_per_iteration=8,
        iterations_per_chunk=100, target_update_period=1000, learning_rate=0.0001,
        epsilon_decay_steps=1_000_000, eval_every=1_000_000, eval_episodes=512,
        keep_checkpoints=1), n_steps=2, episodes=1000, minutes=6.2, sweep_episodes=1000),
}


class Timings:
  """OUT/timings.json: each stage's wall time, device and what it did (a stage run
  again replaces its entry), and the total over the stages. The stages may run on
  different machines (training on a GPU, the table on a CPU)."""

  def __init__(self, out: Path):
    self.path = out / 'timings.json'
    self.data = json.loads(self.path.read_text()) if self.path.exists() else {}
    self.data.pop('device', None)  # the old file-wide entry named only the last machine

  def stamp(self, stage: str, t0: float, **extra):
    self.data[stage] = {'wall_s': time.perf_counter() - t0, 'device': str(jax.devices()[0]),
                        **extra}
    self.data['total_wall_s'] = sum(v['wall_s'] for v in self.data.values()
                                    if isinstance(v, dict) and 'wall_s' in v)
    self.path.write_text(json.dumps(self.data, indent=1))
    print(f'== {stage}: {self.data[stage]["wall_s"]:.0f} s', flush=True)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--out', required=True)
  p.add_argument('--preset', choices=sorted(PRESETS), default='smoke')
  p.add_argument('--stages', nargs='+', default=['meta', 'table'], choices=['meta', 'table'])
  p.add_argument('--meta-steps', type=int, help='meta-steps (summed over envs)')
  p.add_argument('--n-steps', type=int, help='N, low-level steps per meta-step')
  p.add_argument('--episodes', type=int, help='eval-table episodes per row')
  p.add_argument('--minutes', type=float, help='wall-time cap of the training')
  p.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='DQNConfig field over the preset (repeatable)')
  p.add_argument('--env-set', metavar='KEY=VALUE', action='append', default=[],
                 help='env option (both stages; repeatable)')
  p.add_argument('--train-start-fraction', type=float, default=0.5,
                 help='random_start_fraction while training (evaluation starts at cell 0)')
  p.add_argument('--layouts', choices=['pool', 'one'], default='pool',
                 help="train on the TRAIN_SEEDS pool and sweep HELDOUT_SEEDS (default), or "
                      "on course seed 0 alone with no sweep")
  p.add_argument('--heldout', type=int, metavar='K',
                 help='sweep only the first K held-out layouts (a quick look)')
  p.add_argument('--sweep-episodes', type=int, help='episodes per row and held-out layout')
  p.add_argument('--no-video', action='store_true')
  args = p.parse_args(argv)
  preset = PRESETS[args.preset]
  # The edge: strings become typed configs here, nowhere below.
  cfg = preset.config
  if args.meta_steps:
    cfg = dataclasses.replace(cfg, total_steps=args.meta_steps)
  cfg = apply_overrides(cfg, args.set)
  env_kwargs = parse_env_overrides(args.env_set)
  n_steps = args.n_steps or preset.n_steps
  episodes = args.episodes or preset.episodes
  minutes = args.minutes if args.minutes is not None else preset.minutes

  out = Path(args.out).resolve()
  out.mkdir(parents=True, exist_ok=True)
  timings = Timings(out)
  meta_dir = out / 'meta'
  pooled = args.layouts == 'pool'
  if 'meta' in args.stages:
    t0 = time.perf_counter()
    layouts = {'layout_pool': protocol.TRAIN_SEEDS} if pooled else {}
    spec = hier.MetaSpec(ENV, low=LOW, n_steps=n_steps, env_kwargs={
        'random_start_fraction': args.train_start_fraction, **layouts, **env_kwargs},
        eval_env_kwargs={'layout_pool': protocol.VAL_SEEDS,
                         'random_start_fraction': 0.0} if pooled else {})
    res = app.train_meta(app.MetaRun(spec, str(meta_dir), cfg, resume=True,
                                     time_limit_min=minutes))
    timings.stamp('train_meta', t0, env_steps=res.env_steps,
                  low_level_steps_approx=res.env_steps * n_steps, updates=res.updates,
                  best=res.best, last_eval=res.last_eval, interrupted=res.interrupted)
    del res

  if 'table' in args.stages:
    t0 = time.perf_counter()
    heldout = protocol.HELDOUT_SEEDS[:args.heldout] if pooled else ()
    rec = app.eval_table(app.TableRun(
        ENV, str(out / 'table'), meta=str(meta_dir), n_steps=n_steps, episodes=episodes,
        env_kwargs=env_kwargs, course_seeds=heldout,
        sweep_episodes=args.sweep_episodes or preset.sweep_episodes,
        video=not args.no_video))
    timings.stamp('eval_table', t0, eval_wall_s_incl_compile=rec['wall_s_incl_compile'],
                  results={k: {m: v[m] for m in ('success_rate', 'return_mean', 'return_ci95')}
                           for k, v in rec['results'].items()})
  print(f'total wall time of the stages: {timings.data["total_wall_s"]:.0f} s')


if __name__ == '__main__':
  main()
