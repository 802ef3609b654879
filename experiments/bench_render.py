"""Benchmark: `Renderer.render` vmapped vs vmapped per-pixel `mjx.ray`, same scene and rays.

    python -m experiments.bench_render --num-envs 8 64 256 --json runs/bench_render.json
    python -m experiments.bench_render --methods columns dense --num-envs 1024 8192

For each batch size it times (a) `jax.jit(jax.vmap(renderer.render))` (RGB + depth,
textured and lit) for each method asked for, and its depth-only cast
(`renderer.depth`), and (b) `jax.jit(jax.vmap(per-pixel mjx.ray))` (depth and geom id
only) along the very rays the renderer casts (`rays()`), and prints frames/s, the
ratio, and compile times. Timings: one warm-up call, then the
median of `--repeats` calls, each ended by `block_until_ready`.

The scene (`--scene corridor`, default) is a 60-wall corridor: z-aligned brick-textured
wall boxes (some yawed) on a checker floor plane, a directional light and the headlight;
each env's camera gets its own pose along the corridor, level, 0.15 m above the floor.
`--scene course:NAME` takes a course of `mjxnav.arena` instead (its floor, walls and
lights, a camera on a mocap body).

Importable: `run_benchmark(...)` returns the results as a dict; `make_scene`,
`batched_data` and `time_call` serve `render_gallery` and `render_profile`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav import arena
from mjxnav._mjx import mujoco, mjx
from mjxnav.renderer import Renderer, brick_texture


# ------------------------------------------------------------------------- scenes
def corridor_spec(n_walls: int = 60, seed: int = 0):
  """A winding corridor of `n_walls` vertical wall boxes (0.8 m cells) on a floor.

  Walls are 0.05 m thick and 0.3 m tall (a camera at 0.15 m sees no wall tops). A robot
  mocap body carries the camera 'front' (45 deg fovy). Returns (spec, centreline
  segments float (n, 2, 2)).
  """
  rng = np.random.default_rng(seed)
  spec = mujoco.MjSpec()
  spec.visual.headlight.ambient = [0.2, 0.2, 0.2]
  brick = brick_texture(128, 128)
  t = spec.add_texture(name='brick', type=mujoco.mjtTexture.mjTEXTURE_2D,
                       width=brick.shape[1], height=brick.shape[0], nchannel=3)
  t.data = brick.tobytes()
  spec.add_texture(name='grid', type=mujoco.mjtTexture.mjTEXTURE_2D,
                   builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=64, height=64,
                   rgb1=[0.75, 0.75, 0.72], rgb2=[0.55, 0.55, 0.6])
  spec.add_material(name='brick', textures=['', 'brick'], texrepeat=[2.5, 2.5],
                    texuniform=True, specular=0.0)
  spec.add_material(name='floor', textures=['', 'grid'], texrepeat=[2, 2], texuniform=True,
                    specular=0.0)
  wb = spec.worldbody
  wb.add_geom(name='floor', type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
              material='floor', contype=0, conaffinity=0)
  walls, path = _corridor_walls(n_walls, rng)
  for i, (wx, wy, hx, hy) in enumerate(walls):
    # A few walls yawed a little (the columns method handles any yaw).
    yaw = math.radians(rng.uniform(-2, 2)) if rng.uniform() < 0.2 else 0.0
    q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    wb.add_geom(name=f'wall{i}', type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, 0.15],
                pos=[wx, wy, 0.15], quat=q, material='brick', contype=0, conaffinity=0)
  wb.add_light(name='sun', type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 5],
               dir=[0.3, 0.2, -1.0], diffuse=[0.6, 0.6, 0.6], ambient=[0.1, 0.1, 0.1],
               castshadow=False)
  robot = wb.add_body(name='robot', mocap=True, pos=[0, 0, 0])
  robot.add_camera(name='front', pos=[0, 0, 0.15], xyaxes=[0, -1, 0, 0, 0, 1], fovy=45)
  return spec, np.stack([path[:-1], path[1:]], 1)


def _corridor_walls(n_walls: int, rng, cell: float = 0.8, thick: float = 0.025):
  """A self-avoiding corridor on a grid of `cell` m cells: walls on the cell edges the
  path does not cross, collinear edges merged into one box. Returns ([(x, y, half_x,
  half_y)] * n_walls, path cell centres (n, 2))."""
  dirs = [(1, 0), (0, 1), (-1, 0), (0, -1)]
  for attempt in range(1000):
    cells, heading = [(0, 0)], 0
    seen = {(0, 0)}
    while True:
      run = int(rng.integers(2, 5))
      ok = True
      for _ in range(run):
        nxt = (cells[-1][0] + dirs[heading][0], cells[-1][1] + dirs[heading][1])
        # Keep one cell of clearance from earlier cells (walls never cross the path).
        near = [(nxt[0] + a, nxt[1] + b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
        if any(c in seen and c not in cells[-2:] for c in near):
          ok = False
          break
        cells.append(nxt)
        seen.add(nxt)
      walls = _merge_edges(cells)
      if len(walls) >= n_walls or not ok:
        break
      heading = (heading + (1 if rng.uniform() < 0.5 else 3)) % 4
    if len(walls) >= n_walls:
      break
  out = []
  for (axis, line, a, b) in walls[:n_walls]:
    if axis == 0:   # edge along x at y = line
      out.append(((a + b) / 2 * cell, line * cell, (b - a) / 2 * cell + thick, thick))
    else:
      out.append((line * cell, (a + b) / 2 * cell, thick, (b - a) / 2 * cell + thick))
  return out, np.array(cells, np.float64) * cell


def _merge_edges(cells):
  """Edges (axis, line, from, to) of the path's cells that the path does not cross,
  in grid units (cell centres at integers), collinear neighbours merged."""
  on = set(cells)
  nbr = set()
  for p, q in zip(cells[:-1], cells[1:]):
    nbr.add((p, q))
    nbr.add((q, p))
  edges = set()
  for (x, y) in cells:
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
      if ((x, y), (x + dx, y + dy)) in nbr:
        continue
      if dx:   # edge along y at x + dx/2
        edges.add((1, x + dx / 2, y - 0.5, y + 0.5))
      else:    # edge along x at y + dy/2
        edges.add((0, y + dy / 2, x - 0.5, x + 0.5))
  merged = []
  for axis in (0, 1):
    for line in sorted({e[1] for e in edges if e[0] == axis}):
      spans = sorted((e[2], e[3]) for e in edges if e[0] == axis and e[1] == line)
      a, b = spans[0]
      for c, d in spans[1:]:
        if c <= b + 1e-9:
          b = max(b, d)
        else:
          merged.append((axis, line, a, b))
          a, b = c, d
      merged.append((axis, line, a, b))
  del on
  return merged


def make_scene(scene: str, n_walls: int = 60):
  """(mj_model, camera name, centreline segments (n, 2, 2)) for a scene name."""
  if scene == 'corridor':
    spec, segs = corridor_spec(n_walls)
    m = spec.compile()
  elif scene.startswith('course:'):
    course = arena.make_course(scene.split(':', 1)[1])
    spec = mujoco.MjSpec()
    course.add_to_spec(spec)
    robot = spec.worldbody.add_body(name='robot', mocap=True, pos=[0, 0, 0])
    robot.add_camera(name='front', pos=[0, 0, 0.15], xyaxes=[0, -1, 0, 0, 0, 1], fovy=45)
    m = spec.compile()
    c = np.asarray(course.centres, np.float64)
    segs = np.stack([c[:-1], c[1:]], 1)
  else:
    raise SystemExit(f'unknown scene {scene!r}: use corridor or course:NAME')
  return m, 'front', segs


def batched_data(m, camera: str, segs: np.ndarray, num_envs: int, seed: int = 0):
  """mjx.Data batched over envs, each camera level at its own pose in the corridor."""
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  dx = mjx.put_data(m, d)
  rng = np.random.default_rng(seed)
  cam = m.camera(camera).id
  # Positions: on the corridor's centreline (a little off it), random yaw.
  i = rng.integers(0, len(segs), num_envs)
  a = rng.uniform(0.0, 1.0, num_envs)[:, None]
  xy = segs[i, 0] * (1 - a) + segs[i, 1] * a + rng.normal(0, 0.05, (num_envs, 2))
  yaw = rng.uniform(-math.pi, math.pi, num_envs)
  fwd = np.stack([np.cos(yaw), np.sin(yaw), 0 * yaw], -1)
  right = np.stack([np.sin(yaw), -np.cos(yaw), 0 * yaw], -1)
  up = np.broadcast_to([0.0, 0.0, 1.0], fwd.shape)
  mat = np.stack([right, up, -fwd], -1)        # columns: camera x, y, z in world
  pos = np.concatenate([xy, np.full((num_envs, 1), 0.15)], -1)
  batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs,) + x.shape), dx)
  cam_xpos = jnp.broadcast_to(dx.cam_xpos, (num_envs,) + dx.cam_xpos.shape)
  cam_xmat = jnp.broadcast_to(dx.cam_xmat, (num_envs,) + dx.cam_xmat.shape)
  cam_xpos = cam_xpos.at[:, cam].set(jnp.asarray(pos, jnp.float32))
  cam_xmat = cam_xmat.at[:, cam].set(jnp.asarray(mat, jnp.float32))
  return batch.replace(cam_xpos=cam_xpos, cam_xmat=cam_xmat)


# ------------------------------------------------------------------------- timing
def time_call(fn, arg, repeats: int):
  """(median seconds of `repeats` calls of `fn(arg)`, first call's extra seconds: the
  compile)."""
  t0 = time.perf_counter()
  jax.block_until_ready(fn(arg))
  first = time.perf_counter() - t0
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(arg))
    times.append(time.perf_counter() - t0)
  run = statistics.median(times)
  return run, max(first - run, 0.0)


def run_benchmark(num_envs=(8, 64), width: int = 64, height: int = 48,
                  methods=('columns',), scene: str = 'corridor', repeats: int = 5,
                  ray_max_envs: int | None = None, n_walls: int = 60,
                  texture_filter: str = 'mipmap', depth_only: bool = True,
                  verbose: bool = True) -> dict:
  """Times renderer methods and per-pixel mjx.ray; returns a JSON-able dict."""
  m, camera, segs = make_scene(scene, n_walls)
  mx = mjx.put_model(m)
  out = {'device': str(jax.devices()[0]), 'platform': jax.default_backend(),
         'jax': jax.__version__, 'scene': scene, 'ngeom': int(m.ngeom),
         'width': width, 'height': height, 'results': []}
  renderers = {meth: Renderer.build(m, camera, width, height, method=meth,
                                    exclude_bodies=('robot',), texture_filter=texture_filter)
               for meth in methods}
  for meth, r in renderers.items():
    out.setdefault('renderers', {})[meth] = {'describe': r.describe(),
                                             'tests_per_frame': r.tests_per_frame()}
    if verbose:
      print(f'[{meth}] {r.describe()}', flush=True)
  ref = next(iter(renderers.values()))
  cam = m.camera(camera).id

  def ray_frame(d):
    origin, dirs = ref.rays(d)
    dist, gid = jax.vmap(lambda v: mjx.ray(mx, d, origin, v))(dirs.reshape(-1, 3))
    return dist.reshape(height, width), gid.reshape(height, width)

  for b in num_envs:
    batch = batched_data(m, camera, segs, b)
    row = {'num_envs': b}
    for meth, r in renderers.items():
      fn = jax.jit(jax.vmap(r.render))
      run, comp = time_call(fn, batch, repeats)
      row[meth] = {'fps': b / run, 'seconds': run, 'compile_s': comp}
      if depth_only:
        run, _ = time_call(jax.jit(jax.vmap(r.depth)), batch, repeats)
        row[meth]['depth_only_fps'] = b / run
    if ray_max_envs is None or b <= ray_max_envs:
      fn = jax.jit(jax.vmap(ray_frame))
      run, comp = time_call(fn, batch, max(1, min(repeats, 3)))
      row['mjx_ray'] = {'fps': b / run, 'seconds': run, 'compile_s': comp}
      # Sanity: the renderer's depth equals mjx.ray's on these rays.
      dist, _ = fn(batch)
      dep = jax.jit(jax.vmap(ref.depth))(batch)
      dist = np.where(np.asarray(dist) < 0, np.inf, np.asarray(dist))
      fin = np.isfinite(dist) & np.isfinite(np.asarray(dep))
      row['depth_max_abs_diff_vs_mjx_ray'] = float(np.max(np.abs(np.asarray(dep)[fin] -
                                                                dist[fin]))) if fin.any() else None
      for meth in renderers:
        row[meth]['speedup_vs_mjx_ray'] = row[meth]['fps'] / row['mjx_ray']['fps']
        if 'depth_only_fps' in row[meth]:
          row[meth]['depth_only_speedup_vs_mjx_ray'] = (row[meth]['depth_only_fps'] /
                                                         row['mjx_ray']['fps'])
    out['results'].append(row)
    if verbose:
      parts = [f'envs={b:6d}']
      for meth in renderers:
        extra = (f', depth only {row[meth]["depth_only_fps"]:,.0f}'
                 if 'depth_only_fps' in row[meth] else '')
        parts.append(f'{meth}: {row[meth]["fps"]:12,.0f} frames/s '
                     f'(compile {row[meth]["compile_s"]:.1f}s{extra})')
      if 'mjx_ray' in row:
        parts.append(f'mjx.ray: {row["mjx_ray"]["fps"]:10,.0f} frames/s '
                     f'(compile {row["mjx_ray"]["compile_s"]:.1f}s)')
        parts.append('ratio ' + ', '.join(f'{meth} {row[meth]["speedup_vs_mjx_ray"]:.0f}x'
                                          for meth in renderers))
      print(' | '.join(parts), flush=True)
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--num-envs', type=int, nargs='+', default=[8, 64])
  p.add_argument('--width', type=int, default=64)
  p.add_argument('--height', type=int, default=48)
  p.add_argument('--methods', nargs='+', default=['columns', 'dense'],
                 choices=['columns', 'dense', 'auto'])
  p.add_argument('--scene', default='corridor', help="'corridor' or 'course:NAME'")
  p.add_argument('--walls', type=int, default=60, help='walls in the corridor scene')
  p.add_argument('--repeats', type=int, default=5)
  p.add_argument('--ray-max-envs', type=int, default=None,
                 help='skip the (slow) mjx.ray baseline above this batch size')
  p.add_argument('--texture-filter', default='mipmap',
                 choices=['nearest', 'bilinear', 'mipmap'])
  p.add_argument('--no-depth-only', action='store_true',
                 help='skip timing depth-only casts (Renderer.depth)')
  p.add_argument('--json', default=None, help='write the results to this JSON file')
  a = p.parse_args(argv)
  out = run_benchmark(a.num_envs, a.width, a.height, tuple(a.methods), a.scene, a.repeats,
                      a.ray_max_envs, a.walls, a.texture_filter, not a.no_depth_only)
  if a.json:
    os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
    with open(a.json, 'w') as f:
      json.dump(out, f, indent=1)
    print(f'wrote {a.json}')
  return out


if __name__ == '__main__':
  main(sys.argv[1:])
