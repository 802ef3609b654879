"""The columns method: wall boxes seen by a level camera, cast once per image column.

For a camera without roll or pitch every pixel of an image column has the same
horizontal direction. One 2D ray per column against every wall footprint (a slab
test) finds a few candidate walls per column (`cast_walls`); each pixel then tests
only those, from its row's slope, and the walls' surface records are made per column
and broadcast to the pixels (`wall_records`). At build, `wall_boxes` and
`height_classes` pick the walls and how candidates are chosen (docs/RENDERER.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.errors import ConfigError
from mjxnav.renderer import ops, shade
from mjxnav.renderer.scene import BOX, Rows, body_kind


# ------------------------------------------------------------------------ build
def wall_boxes(m, d0, vis: list[int]) -> list[int]:
  """The visible geoms (model ids) the columns method casts: z-aligned boxes that stay
  put (static) or move only as mocap bodies (assumed to stay z-aligned); d0: the
  model's reference pose (mj_forward at qpos0)."""
  return [g for g in vis if int(m.geom_type[g]) == BOX and
          body_kind(m, int(m.geom_bodyid[g])) in ('static', 'mocap') and
          d0.geom_xmat[g][8] > 1 - 1e-6]


def _auto_method(n_visible: int, n_walls: int, cam_mat) -> str:
  """'columns' for >= 4 walls, <= 16 other visible geoms and a level camera (image up
  within 0.5 deg of world z, x axis horizontal; cam_mat (3, 3)), else 'dense'."""
  level = cam_mat[2, 1] > math.cos(math.radians(0.5)) and abs(cam_mat[2, 0]) < 1e-3
  others = n_visible - n_walls
  return 'columns' if n_walls >= 4 and level and others <= 16 else 'dense'


def configure(m, d0, vis: list[int], cam: int, method: str, max_layers: int):
  """(method, col_vis, col_classes) of a Renderer: 'auto' resolved, and for the
  columns method the walls (indices into `vis`) and `height_classes`.

  Raises ConfigError for method='columns' in a scene without walls.
  """
  walls = wall_boxes(m, d0, vis)
  if method == 'auto':
    method = _auto_method(len(vis), len(walls), d0.cam_xmat[cam].reshape(3, 3))
  if method == 'columns' and not walls:
    raise ConfigError("renderer: method='columns' needs visible z-aligned boxes on "
                      "static or mocap bodies (walls); this scene has none: use 'dense'")
  if method != 'columns':
    return method, (), ()
  vidx = {g: i for i, g in enumerate(vis)}
  return method, tuple(vidx[g] for g in walls), height_classes(m, d0, walls, max_layers)


def height_classes(m, d0, walls: list[int], max_layers: int) -> tuple:
  """How each column picks its candidate walls (`Renderer.col_classes`).

  Per distinct (bottom, top) extent of the walls a class: a mask over `walls` of the
  walls covering that extent; the nearest wall of each class per column is a
  candidate (exact while the camera is within every wall's height). With more than
  max_layers classes: ('nearest', max_layers), the max_layers nearest walls.
  """
  z = np.array([d0.geom_xpos[g][2] for g in walls])
  s = np.array([m.geom_size[g][2] for g in walls])
  lo, hi = np.round(z - s, 6), np.round(z + s, 6)
  uniq = sorted(set(zip(lo.tolist(), hi.tolist())))
  if len(uniq) > max_layers:
    return ('nearest', max_layers)
  return tuple(tuple(bool(lo[b] <= cl + 1e-6 and hi[b] >= ch - 1e-6)
                     for b in range(len(walls))) for cl, ch in uniq)


def n_layers(col_classes: tuple) -> int:
  """Candidate walls per pixel of `height_classes`' choice."""
  return col_classes[1] if col_classes[0] == 'nearest' else len(col_classes)


# ------------------------------------------------------------------------- cast
class Layer(NamedTuple):
  """One candidate wall per image column: its column data (W,) and hits (H, W)."""
  j: jax.Array       # int32 (W,): the wall, an index into `Renderer.col_vis`
  r: jax.Array       # float32 (H, W): horizontal distance to the hit (entry; exit from
                     #   inside), valid where `ok` and the pixel's slab test pass
  side: jax.Array    # bool (H, W): the hit is on a side face (else the top or bottom)
  inside: jax.Array  # bool (H, W): the ray starts inside the wall (the hit is its exit)
  xface: jax.Array   # bool (W,): the side face hit is an x face
  olx: jax.Array     # float32 (W,): camera position, wall's local x
  oly: jax.Array     # float32 (W,): camera position, wall's local y
  hlx: jax.Array     # float32 (W,): column direction, wall's local x
  hly: jax.Array     # float32 (W,): column direction, wall's local y
  ex: jax.Array      # float32 (W, 3): the wall's x axis (world)
  ey: jax.Array      # float32 (W, 3): the wall's y axis (world)
  cz: jax.Array      # float32 (W,): the wall centre's z
  ri: jax.Array      # float32 (W,): horizontal entry distance into the footprint
  ro: jax.Array      # float32 (W,): horizontal exit distance
  ok: jax.Array      # bool (W,): the column has a wall in this layer
  zlo: jax.Array     # float32 (W,): the wall's bottom, relative to the camera's z
  zhi: jax.Array     # float32 (W,): the wall's top, relative to the camera's z


def _footprint_slab(hx, hy, ox, oy, sx, sy):
  """2D slab of column rays (local dirs hx, hy) through footprints (half sizes sx, sy)
  from local origins ox, oy: (entry, exit, the face hit is an x face)."""
  ix, iy = 1.0 / ops.safe(hx), 1.0 / ops.safe(hy)
  tx1, tx2 = (-sx - ox) * ix, (sx - ox) * ix
  ty1, ty2 = (-sy - oy) * iy, (sy - oy) * iy
  inx, iny = jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2)
  outx, outy = jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2)
  r_in = jnp.maximum(inx, iny)
  r_out = jnp.minimum(outx, outy)
  # Which face: an x face where the x slab is entered last; seen from inside the
  # footprint (r_in < 0) the hit is the exit, an x face where that slab is left first.
  return r_in, r_out, jnp.where(r_in < 0, outx <= outy, inx >= iny)


def _candidates(key0, col_classes, n_walls):
  """(distance (W,), wall (W,)) per candidate layer, from ranking keys key0 (W, N)."""
  cands = []
  if col_classes and col_classes[0] == 'nearest':
    key = key0
    for _ in range(min(col_classes[1], n_walls)):
      kmin, j = ops.min_argmin(key)
      cands.append((kmin, j))
      key = jnp.where(jnp.arange(key.shape[1])[None] == j[:, None], jnp.inf, key)
  else:
    for mask in col_classes:
      key = key0 if all(mask) else jnp.where(jnp.asarray(np.array(mask)), key0, jnp.inf)
      cands.append(ops.min_argmin(key))
  return cands


def cast_walls(r, o, hdir, k, xpos, xmat):
  """Walls by image column: o (3,) the camera, hdir (W, 2) column directions, k (H, W)
  the pixels' slopes, xpos, xmat the frame's geom poses (float32).

  Returns (r (H, W): horizontal distance to the wall hit, inf where none; the winning
  layer (H, W) int32; a `Layer` per candidate layer).
  """
  gid = np.array([r.scene.geoms.model_ids[i] for i in r.col_vis])
  size = r.scene.geoms.rows.size[np.array(r.col_vis)]                  # (N, 3)
  c = xpos[gid].astype(jnp.float32)                                    # (N, 3)
  mat = xmat[gid].astype(jnp.float32)
  ex, ey = mat[:, :, 0], mat[:, :, 1]                                  # (N, 3)
  rel = o[None, :2] - c[:, :2]
  olx, oly = ops.dot(rel, ex[:, :2]), ops.dot(rel, ey[:, :2])          # (N,)
  # All columns x all walls, reduced straight away (only min/argmin leave the fusion).
  hlx = hdir[:, None, 0] * ex[None, :, 0] + hdir[:, None, 1] * ex[None, :, 1]  # (W, N)
  hly = hdir[:, None, 0] * ey[None, :, 0] + hdir[:, None, 1] * ey[None, :, 1]
  r_in, r_out, _ = _footprint_slab(hlx, hly, olx, oly, size[:, 0], size[:, 1])
  # Rank by entry distance; from inside a footprint, by the exit (as mj_ray's box test).
  key0 = jnp.where((r_in <= r_out) & (r_out >= 0), jnp.where(r_in >= 0, r_in, r_out),
                   jnp.inf)
  cands = _candidates(key0, r.col_classes, len(r.col_vis))
  oz = o[2]
  ik = 1.0 / ops.safe(k)
  best_r = jnp.full(k.shape, jnp.inf)
  best_l = jnp.zeros(k.shape, jnp.int32)
  layers = []
  for li, (kmin, j) in enumerate(cands):
    # Recompute the chosen wall's slab per column (cheaper than gathering from the
    # (W, N) intermediates, which then never need to be stored).
    exj, eyj = ex[j], ey[j]                                            # (W, 3)
    hx, hy = ops.dot(hdir, exj[:, :2]), ops.dot(hdir, eyj[:, :2])
    ri, ro, xface = _footprint_slab(hx, hy, olx[j], oly[j], size[j, 0], size[j, 1])
    ok_col = jnp.isfinite(kmin)
    zc = c[j, 2]
    zlo, zhi = zc - size[j, 2] - oz, zc + size[j, 2] - oz               # (W,)
    rz1, rz2 = zlo * ik, zhi * ik                                      # (H, W)
    rzmin, rzmax = jnp.minimum(rz1, rz2), jnp.maximum(rz1, rz2)
    ent = jnp.maximum(ri, rzmin)
    ext = jnp.minimum(ro, rzmax)
    ok = ok_col & (ent <= ext) & (ext >= 0)
    inside = ent < 0          # the camera is inside the wall: the hit is its exit
    rl = jnp.where(inside, ext, ent)
    rr = jnp.where(ok, rl, jnp.inf)
    better = rr < best_r
    best_r = jnp.where(better, rr, best_r)
    best_l = jnp.where(better, li, best_l)
    side = jnp.where(inside, ro <= rzmax, ri >= rzmin)
    layers.append(Layer(j=j, r=rl, side=side, inside=inside, xface=xface, olx=olx[j],
                        oly=oly[j], hlx=hx, hly=hy, ex=exj, ey=eyj, cz=zc, ri=ri, ro=ro,
                        ok=ok_col, zlo=zlo, zhi=zhi))
  return best_r, best_l, layers


# ---------------------------------------------------------------------- records
def side_normal(L: Layer) -> jax.Array:
  """(W, 3) outward normal of each column's wall face in layer L: the face the
  column's ray enters by, or, from inside the footprint, leaves by."""
  away = jnp.where(L.ri < 0, 1.0, -1.0)[:, None]
  return jnp.where(L.xface[:, None], away * jnp.sign(L.hlx)[:, None] * L.ex,
                   away * jnp.sign(L.hly)[:, None] * L.ey)


def wall_records(r, o, k, best_l, layers, table) -> dict:
  """Surface records (H*W pixels, see `shade`) of the walls hit in `cast_walls`:
  per column, broadcast to its pixels; table: the `frame_table`."""
  oz = o[2]
  rec = None
  for li, L in enumerate(layers):
    row = Rows(table[jnp.asarray(np.array(r.col_vis, np.int32))[L.j]])   # (W, ROW)
    size = row.size
    rl = L.r                                                             # (H, W)
    xl = L.olx[None] + rl * L.hlx[None]
    yl = L.oly[None] + rl * L.hly[None]
    zl = oz + k * rl - L.cz[None]
    side = L.side
    xface = L.xface[None]
    ax = jnp.where(side, jnp.where(xface, 0, 1), 2)
    nside = side_normal(L)                                               # (W, 3)
    # The top (or bottom) faces the camera; from inside, the one the ray leaves by.
    ntop = ops.vec3(0.0, 0.0, jnp.where(L.inside, jnp.sign(k), -jnp.sign(k)))
    n = jnp.where(side[..., None], nside[None], ntop)
    pl = ops.vec3(xl, yl, zl)
    rw = shade.material(Rows(row.a[None]), pl, size[None], ax, r.has_textures)
    rw['n'] = n
    rw['vis'] = jnp.asarray(np.array(r.col_vis, np.int32))[L.j][None]
    rw = {key: jnp.broadcast_to(v, k.shape + v.shape[2:]).reshape((-1,) + v.shape[2:])
          for key, v in rw.items()}
    rec = rw if rec is None else ops.select((best_l == li).reshape(-1), rw, rec)
  return rec
