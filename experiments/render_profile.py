"""Where the renderer's time goes: variants of one frame, timed, plus the compiled HLO.

    python -m experiments.render_profile --num-envs 16384 --json runs/render_profile.json
    python -m experiments.render_profile --num-envs 64 --hlo runs/render_hlo.txt   # CPU check

On the Turtlebot compound course (as `bench_render --scene course:compound`), times
`jax.vmap` of:

  full        render (columns, textured, lit: what the env's camera does)
  nearest     the same with nearest-texel sampling (one texel fetch, not 4 x mip level)
  untextured  the same with textures off (flat material colours)
  unlit       textured, with only ambient light (no model lights, no headlight)
  depth       the cast alone (`Renderer.depth`: no surface records, no shading)
  fused       full, shaded by the fused Pallas kernel (shading='pallas'; also
              fused_nearest, fused_untextured, and other block sizes and warp counts
              than the default 8 rows and 4 warps: fused_rows4, fused_rows16,
              fused_rows32, fused_warps2, fused_warps8, and fused_channels: uint8 stores
              in the kernel), each checked against its XLA variant:
              the share of pixels that differ and the largest difference (of 255)

and, from the compiled executable of `full`, counts the kernels (fusions and other
top-level instructions of the entry computation) and the bytes each writes per frame:
the intermediates that go through device memory between kernels. Their sum against
the card's memory bandwidth bounds the frame rate from below (docs/PERFORMANCE.md).

--baseline MODULE times the same variants of another Renderer (e.g. the previous
version of the file) in the same run, prefixed base_. --variants NAME... times only
those.
"""

from __future__ import annotations

import argparse
import collections
import functools
import importlib
import json
import os
import re

import jax
import numpy as np

from experiments import bench_render
from mjxnav.renderer import pallas as renderer_pallas
from mjxnav.renderer import Renderer

_BYTES = {'pred': 1, 's8': 1, 'u8': 1, 's16': 2, 'u16': 2, 'f16': 2, 'bf16': 2,
          's32': 4, 'u32': 4, 'f32': 4, 's64': 8, 'u64': 8, 'f64': 8}
_SHAPE = re.compile(r'\b(pred|[suf]\d+|bf16)\[([\d,]*)\]')


def _shape_bytes(text: str) -> int:
  """Bytes of every array shape in an HLO result type (tuples summed)."""
  total = 0
  for dt, dims in _SHAPE.findall(text):
    n = 1
    for d in filter(None, dims.split(',')):
      n *= int(d)
    total += n * _BYTES.get(dt, 4)
  return total


def kernel_summary(hlo: str, frames: int) -> dict:
  """Top-level instructions of the ENTRY computation and the bytes they write per frame."""
  entry = hlo[hlo.index('ENTRY'):]
  entry = entry[:entry.index('\n}')]
  kinds = collections.Counter()
  rows = []
  for line in entry.splitlines()[1:]:
    m = re.match(r'\s*(?:ROOT )?%?([\w.\-]+) = (.*?) (\w[\w\-]*)\(', line)
    if not m:
      continue
    name, rtype, op = m.groups()
    if op in ('parameter', 'constant', 'get-tuple-element', 'tuple', 'bitcast'):
      continue
    kind = op
    if op == 'fusion':
      k = re.search(r'kind=(\w+)', line)
      kind = f'fusion:{k.group(1) if k else "?"}'
      callee = re.search(r'calls=%?([\w.\-]+)', line)
      name = callee.group(1) if callee else name
    kinds[kind] += 1
    rows.append((_shape_bytes(rtype) / frames, kind, name))
  rows.sort(reverse=True)
  return {'kernels': sum(kinds.values()), 'by_kind': dict(kinds),
          'bytes_written_per_frame': sum(r[0] for r in rows),
          'largest': [{'bytes_per_frame': b, 'kind': k, 'name': n} for b, k, n in rows[:25]]}


def _shaded(fused, kw, d):
  """`fused.render(d)` with other kernel settings `kw`. It returns the frame and the
  depth, as `render` does: without the depth, XLA drops its write and the variant
  is faster than the default for that alone."""
  t, col, env = fused._fused_inputs(d)
  return renderer_pallas.shade(fused, col, env, **kw), t.reshape(fused.height, fused.width)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--num-envs', type=int, nargs='+', default=[64])
  p.add_argument('--course', default='compound')
  p.add_argument('--repeats', type=int, default=5)
  p.add_argument('--json', default=None)
  p.add_argument('--hlo', default=None, help='write the optimised HLO of `full` here')
  p.add_argument('--no-fused', action='store_true', help='skip the fused-kernel variants')
  p.add_argument('--variants', nargs='+', default=None, metavar='NAME',
                 help='time only these variants (e.g. full fused)')
  p.add_argument('--baseline', default=None, metavar='MODULE',
                 help='also time the variants of the Renderer in MODULE (e.g. an earlier '
                      'version of mjxnav/renderer), prefixed base_, in the same run')
  args = p.parse_args(argv)

  m, camera, segs = bench_render.make_scene(f'course:{args.course}', 60)
  classes = [('', Renderer)]
  if args.baseline:
    classes.append(('base_', importlib.import_module(args.baseline).Renderer))
  variants = {}
  for prefix, cls in classes:
    base = cls.build(m, camera, 64, 48, method='columns', exclude_bodies=('robot',))
    if hasattr(base, 'with_shading'):   # the XLA shading is the baseline, GPU or not
      base = base.with_shading('xla')
    variants.update({
        f'{prefix}full': (base, 'render'),
        f'{prefix}nearest': (base.replace(texture_filter='nearest'), 'render'),
        f'{prefix}untextured': (base.replace(has_textures=False), 'render'),
        f'{prefix}unlit': (base.replace(lights=(), headlight=None, global_ambient=0.6),
                           'render'),
        f'{prefix}depth': (base, 'depth'),
    })
    if not prefix and hasattr(base, 'with_shading') and not args.no_fused:
      fused = base.with_shading('pallas')
      variants.update({
          'fused': (fused, 'render'),
          'fused_nearest': (fused.replace(texture_filter='nearest'), 'render'),
          'fused_untextured': (fused.replace(has_textures=False), 'render'),
      })
      # Other block sizes of the kernel (rows of the image per program).
      for name, kw in (('rows4', dict(rows=4)), ('rows16', dict(rows=16)),
                       ('rows32', dict(rows=32)), ('warps2', dict(num_warps=2)),
                       ('warps8', dict(num_warps=8)), ('channels', dict(channels_out=True))):
        variants[f'fused_{name}'] = (fused, functools.partial(_shaded, fused, kw))
  base = variants['full'][0]
  if args.variants:
    unknown = sorted(set(args.variants) - set(variants))
    if unknown:
      p.error(f'unknown variants {unknown}; choose from {sorted(variants)}')
    variants = {k: v for k, v in variants.items() if k in args.variants}
  out = {'device': str(jax.devices()[0]), 'jax': jax.__version__,
         'describe': base.describe(), 'results': []}
  print(base.describe(), flush=True)
  for b in args.num_envs:
    batch = bench_render.batched_data(m, camera, segs, b)
    row = {'num_envs': b}
    frames = {}
    for name, (r, fn_name) in variants.items():
      fn = jax.jit(jax.vmap(getattr(r, fn_name) if isinstance(fn_name, str) else fn_name))
      try:
        run, comp = bench_render.time_call(fn, batch, args.repeats)
      except Exception as exc:  # a kernel that does not lower here: say so, go on
        row[name] = {'error': f'{type(exc).__name__}: {str(exc)[:2000]}'}
        print(f'envs={b:6d} {name:10s} FAILED {type(exc).__name__}: {str(exc)[:300]}', flush=True)
        continue
      row[name] = {'fps': b / run, 'ms': 1e3 * run, 'compile_s': comp}
      if name in ('full', 'nearest', 'untextured') or name.startswith('fused'):
        frames[name] = np.asarray(fn(batch)[0][:1024]).astype(np.int16)
      ref = {'fused_nearest': 'nearest', 'fused_untextured': 'untextured'}.get(
          name, 'full' if name.startswith('fused') else None)
      if ref in frames and name in frames:
        diff = np.abs(frames[name] - frames[ref]).max(-1)
        row[name]['vs_xla'] = {'frames': int(diff.shape[0]),
                               'pixels_differing': float((diff > 0).mean()),
                               'pixels_over_2': float((diff > 2).mean()),
                               'max_diff': int(diff.max())}
        print(f'  {name} vs {ref}: {row[name]["vs_xla"]}', flush=True)
      if name in ('full', 'base_full'):
        hlo = fn.lower(batch).compile().as_text()
        row[name]['hlo'] = kernel_summary(hlo, b)
        if args.hlo and name == 'full':
          with open(args.hlo, 'w') as f:
            f.write(hlo)
      print(f'envs={b:6d} {name:10s} {b / run:12,.0f} frames/s  {1e3 * run:8.2f} ms'
            f'  (compile {comp:.1f} s)', flush=True)
    for name in ('full', 'base_full'):
      if name not in row:
        continue
      s = row[name]['hlo']
      print(f'  {name}: {s["kernels"]} kernels {s["by_kind"]}; writes '
            f'{s["bytes_written_per_frame"] / 1e3:.1f} kB per frame between kernels',
            flush=True)
      for k in s['largest'][:8]:
        print(f'    {k["bytes_per_frame"] / 1e3:8.1f} kB/frame  {k["kind"]:18s} {k["name"]}')
    out['results'].append(row)
  if args.json:
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w') as f:
      json.dump(out, f, indent=1)


if __name__ == '__main__':
  main()
