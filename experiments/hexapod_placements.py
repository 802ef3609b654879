"""The hexapod's meta-policy on block placements it did not train on.

The terrain course's block starts at x = 0.8 m (`HexapodConfig.obstacle_x`). A
meta-policy that picks the gait from the camera should see a moved block and switch
to the high gait before it, wherever it is. One from proprioception cannot see it:
it can only react once the feet meet the block, or switch at the time (the torso's
progress is not in its input) it learned. The region switcher reads the true region
label, so it moves with the block by construction.

    python -m experiments.hexapod_placements --meta runs/hexmove/cam --out runs/hexmove/cam_x \\
        --obstacle-x 0.6 0.8 1.0 1.2 --episodes 32

For each placement: the table's rows (learned, region switcher, fast gait alone, high
gait alone), each row's success, return and time to the goal, and the share of its
steps on the high gait with the torso before, inside and after the obstacle region
(0.35 m before the face to 0.25 m past the back edge; the region switcher about 0,
100, 0%, up to a meta-step late at each edge). Writes results.json, placements.md,
traces.npz (every episode's torso xy and gait per low-level step) and, per
placement, activation_map_x{X}.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from mjxnav import evaluation


def high_gait_shares(result, zone, high: int) -> tuple[float, float, float]:
  """Share of the low-level steps run on the high gait (meta-action `high`) with the
  torso before, inside and after the obstacle region `zone` (x interval), over every
  episode's trace (NaN where no step fell in a part)."""
  x, active = result.trace_xy[..., 0], result.trace_active
  ran = active >= 0
  parts = (x < zone[0], (x >= zone[0]) & (x < zone[1]), x >= zone[1])
  return tuple(float((active[ran & part] == high).mean()) if (ran & part).any()
               else float('nan') for part in parts)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument('--meta', required=True, help='a train-meta run on hexapod-terrain')
  p.add_argument('--out', required=True)
  p.add_argument('--obstacle-x', type=float, nargs='+', default=[0.6, 0.8, 1.0, 1.2])
  p.add_argument('--episodes', type=int, default=32)
  p.add_argument('--seed', type=int, default=0)
  args = p.parse_args(argv)

  spec = evaluation.read_meta_spec(args.meta)
  if spec.env != 'hexapod-terrain':
    raise SystemExit(f"{args.meta} was trained on {spec.env}, not hexapod-terrain")
  if 'high' not in spec.low:
    raise SystemExit(f"{args.meta} sequences {list(spec.low)}, not the 'high' gait")
  high = spec.low.index('high')  # meta-actions index train-meta's --low list
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  base = {k: v for k, v in spec.env_kwargs.items() if k != 'obstacle_x'}
  record = {'meta': args.meta, 'episodes': args.episodes, 'seed': args.seed,
            'env_kwargs': base, 'device': str(jax.devices()[0]), 'placements': []}
  t_start = time.perf_counter()
  lines = ['| block face x (m) | policy | success | return | time to goal (s) | '
           'high gait before / in / after the obstacle region |', '|---|---|---|---|---|---|']
  traces = {}
  for x in args.obstacle_x:
    t0 = time.perf_counter()
    meta, selectors, names = evaluation.build('hexapod-terrain', spec.low, spec.n_steps,
                                              args.meta, None, {**base, 'obstacle_x': x})
    results = evaluation.make_evaluator(meta, selectors, args.episodes,
                                        keep_traces=args.episodes)(jax.random.PRNGKey(args.seed))
    dt = meta.env.dt
    zone = meta.env.course.zone
    rows = {}
    for name, r in results.items():
      s = r.summary()
      ok = r.success > 0
      shares = high_gait_shares(r, zone, high)
      rows[name] = {**s, 'goal_time_s': float(r.length[ok].mean() * dt) if ok.any() else None,
                    'high_share_before_in_after': [None if np.isnan(v) else v for v in shares]}
      key = f'x{x:.2f}/{evaluation.short_name(name)}'
      traces[key + '/xy'], traces[key + '/active'] = r.trace_xy, r.trace_active
      goal = f"{rows[name]['goal_time_s']:.2f}" if ok.any() else '-'
      pct = ' / '.join('-' if np.isnan(v) else f'{100 * v:.0f}%' for v in shares)
      lines.append(f"| {x:.2f} | {name} | {100 * s['success_rate']:.0f}% | "
                   f"{s['return_mean']:.1f} | {goal} | {pct} |")
    evaluation.write_activation_maps(meta, results, names[:len(spec.low)],
                                     out / f'activation_map_x{x:.2f}.png')
    record['placements'].append({'obstacle_x': x, 'rows': rows,
                                 'wall_s': time.perf_counter() - t0})
    print('\n'.join(lines[-len(results):]), flush=True)
    (out / 'results.json').write_text(json.dumps(record, indent=1))
  np.savez_compressed(out / 'traces.npz', **traces)
  record['wall_s'] = time.perf_counter() - t_start
  (out / 'results.json').write_text(json.dumps(record, indent=1))
  (out / 'placements.md').write_text(
      f"{args.meta} on hexapod-terrain, {args.episodes} episodes per row, seed {args.seed}\n\n"
      + '\n'.join(lines) + '\n')
  print(f"wall {record['wall_s']:.0f} s; wrote {out}/: results.json, placements.md, "
        f"traces.npz, activation_map_x*.png")


if __name__ == '__main__':
  main()
