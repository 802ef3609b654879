"""A JAX raycast camera and LIDAR for MJX scenes (`Renderer`).

MJX's JAX backend has no camera and `mjx.ray` sees neither height fields nor cylinders,
so this module casts its own rays. A `Renderer` is built once from a `mujoco.MjModel`
(everything that does not change while simulating is analysed and tabulated then:
which geoms are visible, their types, sizes, materials, textures, lights, which boxes
are walls that can be cast per image column) and then renders one `mjx.Data` with a
pure function; `jax.vmap` it over a batch of data and `jax.jit` it:

    renderer = Renderer.build(mj_model, 'front', 64, 48, exclude_bodies=('base',))
    rgb, depth = jax.jit(jax.vmap(renderer.render))(batched_data)
    ranges = jax.vmap(lambda d: renderer.lidar(d, 'lidar'))(batched_data)

Two ways of casting the camera's rays (see docs/RENDERER.md):

* ``'dense'``: every pixel's ray against every visible geom (planes, boxes, spheres,
  capsules, ellipsoids, cylinders, height fields, meshes by brute force), vectorised,
  exact (agrees with `mujoco.mj_ray` to float32 rounding).
* ``'columns'``: for scenes of vertical (z-aligned) boxes on static or mocap bodies —
  walls — seen by a level camera. All pixels of an image column then share one
  horizontal direction, so one 2D ray per column finds the few candidate walls; each
  pixel then tests only those candidates from its elevation. Any other visible geoms
  (the floor, a goal marker) are cast densely and merged by depth. A tilted camera is
  rendered as if levelled (same position and yaw); `rays()` returns the rays used.

Shading follows MuJoCo's classic OpenGL renderer where it is well defined: colour from
geom/material rgba times the material's 2D texture (mapped as MuJoCo maps it on planes,
boxes and height fields), Lambert (diffuse + ambient) lighting from the model's lights
(directional, spot, point) and the headlight, plus optional linear fog.
"""

from __future__ import annotations

import math
import warnings
from typing import Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.renderer import pallas as renderer_pallas
from mjxnav._mjx import mujoco, mjx
from mjxnav.errors import ConfigError, ModelError, unknown

__all__ = ['Renderer', 'brick_texture', 'lidar_angles', 'METHODS', 'SHADINGS',
           'TEXTURE_FILTERS']

METHODS = ('auto', 'dense', 'columns')
SHADINGS = ('xla', 'pallas', 'auto')
TEXTURE_FILTERS = ('nearest', 'bilinear', 'mipmap')

# mjtGeom values of the geoms we cast against.
_PLANE, _HFIELD, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = range(8)
_TYPE_NAMES = ('plane', 'hfield', 'sphere', 'capsule', 'ellipsoid', 'cylinder', 'box',
               'mesh')
# Texture mapping modes (geom int table, column 2).
_TEX_NONE, _TEX_BOX, _TEX_PLANAR = 0, 1, 2
# Light types (mjtLightType).
_SPOT, _DIRECTIONAL, _POINT = 0, 1, 2

# Divisor floor: keeps 1/x finite (and signed) for ray components that are exactly 0.
_TINY = 1e-20
# MuJoCo's default geom rgba; a geom rgba different from it overrides the material's.
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)

# Columns of the per-geom float table.
_F_RGBA, _F_EMISSION, _F_SIZE, _F_REP, _F_UNIFORM, _F_PLANAR = 0, 4, 5, 8, 10, 11
_NF = 16
# Columns of the per-geom int table.
_I_TYPE, _I_TEX, _I_TEXMODE = 0, 1, 2
_NI = 4


# ------------------------------------------------------------------------- small math
def _safe(x):
  """x with |x| >= _TINY, sign kept (so that 1/x and a/x stay finite)."""
  return jnp.where(jnp.abs(x) < _TINY, jnp.where(x < 0, -_TINY, _TINY), x)


def _to_local(mat, v):
  """mat^T v for rotation matrices mat (..., 3, 3) and vectors v (..., 3), elementwise.

  Elementwise (not einsum) so that the GPU's TF32 matmul default never touches geometry.
  """
  return (v[..., 0:1] * mat[..., 0, :] + v[..., 1:2] * mat[..., 1, :] +
          v[..., 2:3] * mat[..., 2, :])


def _to_world(mat, v):
  """mat v, elementwise (see `_to_local`)."""
  return (v[..., 0:1] * mat[..., :, 0] + v[..., 1:2] * mat[..., :, 1] +
          v[..., 2:3] * mat[..., :, 2])


def _dot(a, b):
  """Dot product over the last axis (size 2 or 3), unrolled: a reduction over a tiny
  axis would end an XLA fusion and materialise its operands per pixel."""
  out = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
  return out + a[..., 2] * b[..., 2] if a.shape[-1] == 3 and b.shape[-1] == 3 else out


def _norm(v):
  return jnp.sqrt(_dot(v, v))


def _normalize(v):
  return v / jnp.maximum(_norm(v), 1e-30)[..., None]


def _max3(x):
  return jnp.maximum(jnp.maximum(x[..., 0], x[..., 1]), x[..., 2])


def _min3(x):
  return jnp.minimum(jnp.minimum(x[..., 0], x[..., 1]), x[..., 2])


def _argmax3(x):
  """argmax over a last axis of size 3, elementwise (first index wins ties)."""
  a, b, c = x[..., 0], x[..., 1], x[..., 2]
  return jnp.where((a >= b) & (a >= c), 0, jnp.where(b >= c, 1, 2))


def _vec3(x, y, z):
  """Vectors (..., 3) from components (broadcast against each other), built with
  selects on a lane index: a stack or concatenate of per-pixel arrays is a separate
  XLA kernel that stores its operands, a select fuses with its producers and users."""
  x, y, z = jnp.broadcast_arrays(x, y, z)
  lane = jax.lax.broadcasted_iota(jnp.int32, x.shape + (3,), x.ndim)
  return jnp.where(lane == 0, x[..., None], jnp.where(lane == 1, y[..., None], z[..., None]))


def _unit3(ax, dtype=jnp.float32):
  """One-hot (..., 3) of axis indices, elementwise."""
  lane = jax.lax.broadcasted_iota(jnp.int32, jnp.shape(ax) + (3,), jnp.ndim(ax))
  return (lane == jnp.asarray(ax)[..., None]).astype(dtype)


def _min_argmin(t, axis=1):
  """(min, argmin) along `axis` as one variadic reduction (lowest index wins ties), so
  that the reduced operand is consumed inside the fusion that produces it and never
  stored (argmin followed by a gather of the minimum would store it)."""
  if t.shape[axis] == 1:
    return jnp.squeeze(t, axis), jnp.zeros(jnp.squeeze(t, axis).shape, jnp.int32)
  idx = jax.lax.broadcasted_iota(jnp.int32, t.shape, axis)

  def better(a, b):
    (va, ia), (vb, ib) = a, b
    take_a = (va < vb) | ((va == vb) & (ia < ib))
    return jnp.where(take_a, va, vb), jnp.where(take_a, ia, ib)

  return jax.lax.reduce((t, idx), (jnp.array(jnp.inf, t.dtype), jnp.int32(0)), better,
                        (axis,))


def _first_root(b, disc, a=1.0):
  """Smallest root >= 0 of a t^2 + 2 b t + c = 0 given disc = b^2 - a c (inf if none).

  Returns (t, t0, t1) with the two roots (inf where there is no real root).
  """
  ok = disc >= 0
  sq = jnp.sqrt(jnp.where(ok, disc, 0.0))
  t0 = jnp.where(ok, (-b - sq) / a, jnp.inf)
  t1 = jnp.where(ok, (-b + sq) / a, jnp.inf)
  t = jnp.where(t0 >= 0, t0, jnp.where(t1 >= 0, t1, jnp.inf))
  return t, t0, t1


# Geom types whose local normals (`Renderer._local_normal`) are already unit vectors.
_UNIT_NORMAL_TYPES = frozenset({_PLANE, _BOX, _MESH})


def _unit_normal(n, types):
  """n (P, 3) normalised, unless every geom type in `types` gives unit normals: XLA
  does not duplicate a per-pixel divide into its several users, it stores it."""
  return n if set(types) <= _UNIT_NORMAL_TYPES else _normalize(n)


def _lerp_packed(a, b, w):
  """(a (256 - w) + b w) / 256 per 8-bit channel of packed 0x00RRGGBB uint32 texels,
  w uint32 in [0, 256]. Red and blue blend in one product, green in another: each
  channel has 8 bits of headroom above it, so no channel carries into the next."""
  rb, g = jnp.uint32(0xFF00FF), jnp.uint32(0x00FF00)
  v = 256 - w
  out_rb = (((a & rb) * v + (b & rb) * w) >> 8) & rb
  out_g = (((a & g) * v + (b & g) * w) >> 8) & g
  return out_rb | out_g


def _select(mask, a: dict, b: dict) -> dict:
  """Fieldwise where(mask, a, b) of two record dicts (mask (P,), fields (P, ...))."""
  out = {}
  for key in a:
    m = mask.reshape(mask.shape + (1,) * (a[key].ndim - mask.ndim))
    out[key] = jnp.where(m, a[key], b[key])
  return out


# ------------------------------------------------------- ray-primitive intersections
# All take the ray in the geom's local frame, o (..., 3) and unit d (..., 3), and the
# geom size (..., 3), broadcast against each other; they return the distance along the
# ray to the first surface hit at t >= 0, inf if none (as mujoco.mj_ray, which they
# mirror; discriminants are formed from the ray's closest approach, which keeps float32
# accurate far from the geom).


def _hit_plane(o, d, size):
  t = -o[..., 2] / _safe(d[..., 2])
  p0 = o[..., 0] + t * d[..., 0]
  p1 = o[..., 1] + t * d[..., 1]
  ok = (d[..., 2] < -1e-15) & (t >= 0)
  ok &= (size[..., 0] <= 0) | (jnp.abs(p0) <= size[..., 0])
  ok &= (size[..., 1] <= 0) | (jnp.abs(p1) <= size[..., 1])
  return jnp.where(ok, t, jnp.inf)


def _sphere_roots(o, d, r):
  b = _dot(o, d)
  q = o - b[..., None] * d
  return _first_root(b, r * r - _dot(q, q))


def _hit_sphere(o, d, size):
  return _sphere_roots(o, d, size[..., 0])[0]


def _cyl_side(o, d, r, h):
  """Round side of a z-axis cylinder of radius r, half-height h (first root, as mj_ray)."""
  a = d[..., 0] ** 2 + d[..., 1] ** 2
  a_safe = jnp.maximum(a, 1e-30)
  b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
  qx = o[..., 0] - b / a_safe * d[..., 0]
  qy = o[..., 1] - b / a_safe * d[..., 1]
  disc = a * (r * r - qx * qx - qy * qy)
  t, _, _ = _first_root(b, jnp.where(a > 1e-30, disc, -1.0), a_safe)
  return jnp.where(jnp.abs(o[..., 2] + t * d[..., 2]) <= h, t, jnp.inf)


def _hit_capsule(o, d, size):
  r, h = size[..., 0], size[..., 1]
  t = _cyl_side(o, d, r, h)
  for sign in (1.0, -1.0):
    c = _vec3(0.0, 0.0, sign * h)
    _, t0, t1 = _sphere_roots(o - c, d, r)
    for ti in (t0, t1):
      z = o[..., 2] + ti * d[..., 2]
      cap = (z >= h) if sign > 0 else (z <= -h)
      t = jnp.where((ti >= 0) & cap & (ti < t), ti, t)
  return t


def _hit_ellipsoid(o, d, size):
  s = 1.0 / size
  os_, ds = o * s, d * s
  a = _dot(ds, ds)
  b = _dot(os_, ds)
  q = os_ - (b / a)[..., None] * ds
  return _first_root(b, a * (1.0 - _dot(q, q)), a)[0]


def _hit_cylinder(o, d, size):
  r, h = size[..., 0], size[..., 1]
  t = _cyl_side(o, d, r, h)
  inv = 1.0 / _safe(d[..., 2])
  for sign in (1.0, -1.0):
    tc = (sign * h - o[..., 2]) * inv
    px = o[..., 0] + tc * d[..., 0]
    py = o[..., 1] + tc * d[..., 1]
    ok = (tc >= 0) & (px * px + py * py <= r * r) & (jnp.abs(d[..., 2]) > 1e-15)
    t = jnp.where(ok & (tc < t), tc, t)
  return t


def _slab(o, d, lo, hi):
  """Entry and exit distances of a ray through the box [lo, hi] (per axis)."""
  inv = 1.0 / _safe(d)
  t1 = (lo - o) * inv
  t2 = (hi - o) * inv
  return _max3(jnp.minimum(t1, t2)), _min3(jnp.maximum(t1, t2))


def _hit_box(o, d, size):
  tmin, tmax = _slab(o, d, -size, size)
  ok = (tmin <= tmax) & (tmax >= 0)
  return jnp.where(ok, jnp.where(tmin >= 0, tmin, tmax), jnp.inf)


_HIT = {_PLANE: _hit_plane, _SPHERE: _hit_sphere, _CAPSULE: _hit_capsule,
        _ELLIPSOID: _hit_ellipsoid, _CYLINDER: _hit_cylinder, _BOX: _hit_box}


def _hit_triangles(o, d, v0, e1, e2):
  """Moller-Trumbore, double-sided (as mj_ray): o (3,), d (P, 3), triangles (F, 3).

  Returns t (P, F), inf where the ray misses.
  """
  pvec = jnp.cross(d[:, None, :], e2[None, :, :])                 # (P, F, 3)
  det = _dot(e1[None], pvec)
  inv = 1.0 / _safe(det)
  tvec = o[None, :] - v0                                          # (F, 3)
  u = _dot(tvec[None], pvec) * inv
  qvec = jnp.cross(tvec, e1)                                      # (F, 3)
  v = _dot(d[:, None, :], qvec[None]) * inv
  t = _dot(e2, qvec)[None] * inv
  ok = (jnp.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
  return jnp.where(ok, t, jnp.inf)


def _hf_surface(h, nrow, ncol, sx, sy, x, y):
  """Cell, triangle and height data of MuJoCo's triangulated height field at (x, y).

  h: (nrow, ncol) normalised elevations. MuJoCo splits cell (r, c) along the diagonal
  from vertex (r, c) to (r+1, c+1); triangle A (u >= v) holds vertex (r, c+1), B the
  vertex (r+1, c). Returns (height in [0, 1] units, dh/du, dh/dv) with u, v the cell
  coordinates along x and y.
  """
  dx, dy = 2 * sx / (ncol - 1), 2 * sy / (nrow - 1)
  gx, gy = (x + sx) / dx, (y + sy) / dy
  c = jnp.clip(jnp.floor(gx), 0, ncol - 2).astype(jnp.int32)
  r = jnp.clip(jnp.floor(gy), 0, nrow - 2).astype(jnp.int32)
  u, v = gx - c, gy - r
  h00, h10 = h[r, c], h[r, c + 1]
  h01, h11 = h[r + 1, c], h[r + 1, c + 1]
  in_a = u >= v
  du = jnp.where(in_a, h10 - h00, h11 - h01)
  dv = jnp.where(in_a, h11 - h10, h01 - h00)
  return h00 + du * u + dv * v, du, dv


def _hit_hfield(o, d, h, nrow, ncol, sx, sy, sz, sb):
  """Ray vs MuJoCo height field in its local frame: o (3,), d (P, 3) -> t (P,).

  The solid is the base box z in [-sb, 0] under the triangulated surface z = sz * h
  (its sides included, as mj_rayHfield). Rays are walked cell by cell (a 2D DDA over
  the grid, vectorised over rays; the loop ends when every ray has hit or left).
  """
  lo = jnp.array([-sx, -sy, -sb], jnp.float32)
  hi = jnp.array([sx, sy, sz], jnp.float32)
  tmin, tmax = _slab(o[None], d, lo, hi)
  inside = (tmin <= tmax) & (tmax >= 0)
  # Entering through a side (or the bottom) below the surface's edge: that is the hit.
  pe = o[None] + jnp.maximum(tmin, 0)[:, None] * d
  he, _, _ = _hf_surface(h, nrow, ncol, sx, sy, pe[:, 0], pe[:, 1])
  t_enter = jnp.where(inside & (tmin >= 0) & (pe[:, 2] <= sz * he + 1e-6), tmin, jnp.inf)

  dx, dy = 2 * sx / (ncol - 1), 2 * sy / (nrow - 1)
  gx0, gy0 = (o[0] + sx) / dx, (o[1] + sy) / dy          # grid coordinates at t = 0
  gdx, gdy = d[:, 0] / dx, d[:, 1] / dy                  # per unit t
  ts = jnp.maximum(tmin, 0.0)
  cx = jnp.clip(jnp.floor(gx0 + ts * gdx), 0, ncol - 2).astype(jnp.int32)
  cy = jnp.clip(jnp.floor(gy0 + ts * gdy), 0, nrow - 2).astype(jnp.int32)
  stepx = jnp.where(gdx > 0, 1, -1).astype(jnp.int32)
  stepy = jnp.where(gdy > 0, 1, -1).astype(jnp.int32)
  igx = 1.0 / _safe(gdx)
  igy = 1.0 / _safe(gdy)
  tmx = jnp.where(jnp.abs(gdx) < 1e-12, jnp.inf, (cx + (gdx > 0) - gx0) * igx)
  tmy = jnp.where(jnp.abs(gdy) < 1e-12, jnp.inf, (cy + (gdy > 0) - gy0) * igy)
  tdx, tdy = jnp.abs(igx), jnp.abs(igy)
  active = inside & jnp.isinf(t_enter)
  eps = 1e-5

  def cell_hit(cx, cy, t0, t1):
    h00, h10 = h[cy, cx], h[cy, cx + 1]
    h01, h11 = h[cy + 1, cx], h[cy + 1, cx + 1]
    u0, v0 = gx0 - cx, gy0 - cy
    best = jnp.full(cx.shape, jnp.inf)
    for a1, a2, in_tri in ((h10 - h00, h11 - h10, lambda u, v: u >= v - 1e-6),
                           (h11 - h01, h01 - h00, lambda u, v: v >= u - 1e-6)):
      den = d[:, 2] - sz * (a1 * gdx + a2 * gdy)
      num = sz * (h00 + a1 * u0 + a2 * v0) - o[2]
      t = num / _safe(den)
      u, v = u0 + t * gdx, v0 + t * gdy
      ok = (t >= t0 - eps) & (t <= t1 + eps) & (t >= 0) & in_tri(u, v)
      ok &= (u >= -1e-4) & (u <= 1 + 1e-4) & (v >= -1e-4) & (v <= 1 + 1e-4)
      ok &= jnp.abs(den) > 1e-15
      best = jnp.where(ok & (t < best), t, best)
    return best

  def cond(state):
    step, _, _, _, _, _, _, active = state
    return (step < (nrow + ncol)) & jnp.any(active)

  def body(state):
    step, cx, cy, tmx, tmy, tcur, thit, active = state
    tnext = jnp.minimum(jnp.minimum(tmx, tmy), tmax)
    t = cell_hit(cx, cy, tcur, tnext)
    found = active & jnp.isfinite(t)
    thit = jnp.where(found, t, thit)
    movex = tmx < tmy
    cx = jnp.where(movex, cx + stepx, cx)
    cy = jnp.where(movex, cy, cy + stepy)
    tcur = jnp.where(movex, tmx, tmy)
    tmx = jnp.where(movex, tmx + tdx, tmx)
    tmy = jnp.where(movex, tmy, tmy + tdy)
    active &= ~found & (tcur <= tmax) & (cx >= 0) & (cx <= ncol - 2) & (cy >= 0)
    active &= cy <= nrow - 2
    return step + 1, cx, cy, tmx, tmy, tcur, thit, active

  state = (jnp.int32(0), cx, cy, tmx, tmy, ts, jnp.full(ts.shape, jnp.inf), active)
  thit = jax.lax.while_loop(cond, body, state)[6]
  return jnp.minimum(t_enter, thit)


# ------------------------------------------------------------------------ textures
def brick_texture(width: int = 128, height: int = 128, *, rows: int = 8,
                  bricks_per_row: int = 4, mortar: int = 2,
                  brick_rgb=(150, 62, 40), mortar_rgb=(200, 195, 185),
                  variation: float = 0.15, noise: float = 5.0,
                  seed: int = 0) -> np.ndarray:
  """A running-bond brick texture that tiles seamlessly, uint8 (height, width, 3).

  `rows` courses of `bricks_per_row` bricks, every other course shifted by half a brick,
  mortar joints `mortar` texels wide along the top and left of each brick. Each brick
  gets its own brightness (+-`variation`), so bricks stay distinguishable at 64x48.
  Row 0 is the top of the image (MuJoCo's `tex_data` order).

  On a box wall use a material with `texuniform="true"`; with this renderer one
  texture period is then 2/texrepeat metres along every face (see docs/RENDERER.md).
  """
  if width < bricks_per_row * 2 or height < rows * 2:
    raise ConfigError(f'brick_texture: {width}x{height} texels is too small for {rows} '
                      f'rows of {bricks_per_row} bricks; use at least '
                      f'{bricks_per_row * 2}x{rows * 2}')
  rng = np.random.default_rng(seed)
  yy, xx = np.mgrid[0:height, 0:width]
  row = yy * rows // height
  y0 = (row * height + rows - 1) // rows          # first texel row of each course
  shift = (row % 2) * (width // (2 * bricks_per_row))
  xs = (xx + shift) % width
  col = xs * bricks_per_row // width
  x0 = (col * width + bricks_per_row - 1) // bricks_per_row
  is_mortar = ((yy - y0) < mortar) | ((xs - x0) < mortar)
  shade = 1.0 + rng.uniform(-variation, variation, size=(rows, bricks_per_row))
  tex = np.where(is_mortar[..., None], np.asarray(mortar_rgb, np.float32),
                 np.asarray(brick_rgb, np.float32) * shade[row, col][..., None])
  tex = tex + rng.normal(0.0, noise, tex.shape)
  return np.clip(np.round(tex), 0, 255).astype(np.uint8)


def _mip_pyramid(tex: np.ndarray) -> list[np.ndarray]:
  """Box-filtered mip levels of a float (h, w, 3) texture, down to 1 texel."""
  levels = [tex]
  while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
    t = levels[-1]
    h2, w2 = max(t.shape[0] // 2, 1), max(t.shape[1] // 2, 1)
    t = t[:h2 * 2 if t.shape[0] > 1 else 1, :w2 * 2 if t.shape[1] > 1 else 1]
    fy, fx = (2 if t.shape[0] > 1 else 1), (2 if t.shape[1] > 1 else 1)
    t = t.reshape(h2, fy, w2, fx, 3).mean(axis=(1, 3))
    levels.append(t)
  return levels


def lidar_angles(n_rays: int = 360, fov: float = 2 * math.pi) -> np.ndarray:
  """Scan angles (radians, in the site's xy-plane, counter-clockwise from its +x).

  A full circle (fov >= 2*pi) starts along +x: i * 2*pi / n. A partial scan is centred
  on +x and includes both ends: -fov/2 + i * fov / (n - 1).
  """
  if n_rays < 1:
    raise ConfigError(f'lidar: n_rays must be >= 1, got {n_rays}')
  if not fov > 0:
    raise ConfigError(f'lidar: fov must be > 0 radians, got {fov}')
  i = np.arange(n_rays, dtype=np.float64)
  if fov >= 2 * math.pi - 1e-9:
    return (i * (2 * math.pi / n_rays)).astype(np.float32)
  if n_rays == 1:
    return np.zeros(1, np.float32)
  return (-fov / 2 + i * (fov / (n_rays - 1))).astype(np.float32)


# -------------------------------------------------------------------- model analysis
def _name_or_id(m, obj, key, kind: str, count: int) -> int:
  if isinstance(key, (int, np.integer)):
    if not 0 <= int(key) < count:
      raise ConfigError(f'{kind} id {int(key)} out of range: the model has {count}')
    return int(key)
  i = mujoco.mj_name2id(m, obj, key)
  if i < 0:
    names = [mujoco.mj_id2name(m, obj, j) for j in range(count)]
    raise unknown(kind, key, [n for n in names if n])
  return i


def _body_kind(m, b: int) -> str:
  """'static' (welded to the world), 'mocap' (welded to a mocap body) or 'moving'."""
  while b != 0:
    if m.body_mocapid[b] >= 0:
      return 'mocap'
    if m.body_jntnum[b] > 0:
      return 'moving'
    b = int(m.body_parentid[b])
  return 'static'


def _subtree(m, roots) -> set[int]:
  roots = set(int(r) for r in roots)
  out = set()
  for b in range(m.nbody):
    a = b
    while True:
      if a in roots:
        out.add(b)
        break
      if a == 0:
        break
      a = int(m.body_parentid[a])
  return out


def _geom_colour(m, g: int):
  """(rgba, matid) as MuJoCo's renderer shows geom g."""
  rgba = np.array(m.geom_rgba[g], np.float64)
  mat = int(m.geom_matid[g])
  if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
    rgba = np.array(m.mat_rgba[mat], np.float64)
  return rgba, mat


def _tex_image(m, t: int) -> np.ndarray:
  """Texture t as float32 (h, w, 3) in [0, 1], row 0 first in tex_data."""
  w, h, c = int(m.tex_width[t]), int(m.tex_height[t]), int(m.tex_nchannel[t])
  a = int(m.tex_adr[t])
  data = np.asarray(m.tex_data[a:a + w * h * c], np.float32).reshape(h, w, c)
  if c == 1:
    data = np.repeat(data, 3, axis=2)
  return data[..., :3] / 255.0


# ------------------------------------------------------------------------- renderer
def _side_normal(L: dict) -> jax.Array:
  """(W, 3) outward normal of each column's wall face (`Renderer._columns` layer L):
  the face the column's ray enters by, or, from inside the footprint, leaves by."""
  away = jnp.where(L['ri'] < 0, 1.0, -1.0)[:, None]
  return jnp.where(L['xface'][:, None], away * jnp.sign(L['hlx'])[:, None] * L['ex'],
                   away * jnp.sign(L['hly'])[:, None] * L['ey'])


@flax.struct.dataclass
class Renderer:
  """A raycast camera (RGB, depth, geom ids) and planar LIDAR for one MuJoCo model.

  Build with `Renderer.build`. Array fields are pytree nodes (tables of geoms,
  textures, height fields, meshes); everything else is static configuration, so a
  Renderer can be closed over or passed to `jax.jit` (recompiling only when the
  static configuration changes).
  """
  # --- arrays (pytree nodes)
  geom_f: jax.Array        # float32 (G, 16): rgba, emission, size, texrepeat, ...
  geom_i: jax.Array        # int32 (G, 4): type, texture, texture mode, spare
  vis_geom: jax.Array      # int32 (G,): model geom id of each visible geom
  texels: jax.Array        # uint32 (N, 4): RGB packed 0x00RRGGBB, all mip levels of all
                           #   used 2D textures; per texel itself and its right, lower
                           #   and lower-right neighbours (one gather per sample)
  tex_info: jax.Array      # int32 (T, L, 3): offset, width, height of each level
  tex_nlev: jax.Array      # int32 (T,): number of mip levels of each texture
  hf_data: tuple           # float32 (nrow, ncol) per height field (normalised heights)
  mesh_tri: tuple          # float32 (F, 3, 3) triangles per mesh geom (geom frame)
  # --- static configuration
  width: int = flax.struct.field(pytree_node=False, default=64)
  height: int = flax.struct.field(pytree_node=False, default=48)
  method: str = flax.struct.field(pytree_node=False, default='dense')
  camera_id: int = flax.struct.field(pytree_node=False, default=0)
  tan_half_fovy: float = flax.struct.field(pytree_node=False, default=0.414)
  vis_ids: tuple = flax.struct.field(pytree_node=False, default=())     # model geom ids
  vis_types: tuple = flax.struct.field(pytree_node=False, default=())
  vis_bodies: tuple = flax.struct.field(pytree_node=False, default=())
  body_rootid: tuple = flax.struct.field(pytree_node=False, default=())
  site_names: tuple = flax.struct.field(pytree_node=False, default=())
  site_bodyid: tuple = flax.struct.field(pytree_node=False, default=())
  col_vis: tuple = flax.struct.field(pytree_node=False, default=())     # column boxes
  col_classes: tuple = flax.struct.field(pytree_node=False, default=())  # masks
  hfields: tuple = flax.struct.field(pytree_node=False, default=())   # (vis, nr, nc, sizes)
  meshes: tuple = flax.struct.field(pytree_node=False, default=())    # vis idx per mesh
  lights: tuple = flax.struct.field(pytree_node=False, default=())
  headlight: tuple | None = flax.struct.field(pytree_node=False, default=None)
  global_ambient: float = flax.struct.field(pytree_node=False, default=0.0)
  fog: tuple | None = flax.struct.field(pytree_node=False, default=None)
  background: tuple = flax.struct.field(pytree_node=False, default=(0.0, 0.0, 0.0))
  texture_filter: str = flax.struct.field(pytree_node=False, default='mipmap')
  has_textures: bool = flax.struct.field(pytree_node=False, default=False)
  shading: str = flax.struct.field(pytree_node=False, default='xla')

  # ------------------------------------------------------------------------ build
  @classmethod
  def build(cls, mj_model: mujoco.MjModel, camera: str | int, width: int, height: int,
            *, method: str = 'auto', exclude_bodies: Sequence[str | int] = (),
            headlight: bool = True, fog: tuple[float, float] | None = None,
            background: tuple[float, float, float] | None = None,
            geom_groups: Sequence[int] = (0, 1, 2), texture_filter: str = 'mipmap',
            max_layers: int = 4, max_mesh_faces: int = 4096,
            shading: str = 'auto') -> 'Renderer':
    """Analyses `mj_model` once and returns a Renderer for camera `camera`.

    Args:
      mj_model: the compiled model (the same one the mjx.Model came from).
      camera: camera name or id; MuJoCo's convention: looks along its -z, y up,
        `fovy` vertical, pixel (0, 0) top-left.
      width, height: image size in pixels.
      method: 'dense', 'columns' or 'auto' (columns when the scene has wall boxes and
        the camera is level in the model's reference pose, else dense).
      exclude_bodies: bodies (names or ids) whose subtrees are invisible, e.g. the
        robot carrying the camera.
      headlight: light from the camera as MuJoCo's headlight (`m.vis.headlight`; off
        where the model sets `active="0"`). False: no headlight.
      fog: (start, end) in metres: linear blend towards the background colour.
      background: RGB in [0, 1] where no geom is hit; default: the mean colour of the
        model's skybox texture, black if it has none (as `mujoco.Renderer`).
      geom_groups: geom groups that are visible; default that of `mujoco.Renderer`.
      texture_filter: 'nearest', 'bilinear' or 'mipmap' (bilinear on the mip level
        matching each pixel's footprint; anti-aliased).
      max_layers: most candidate walls per image column in the columns method.
      max_mesh_faces: limit on the mesh triangles cast by brute force.
      shading: how RGB frames are shaded: 'xla' (jax.numpy), 'pallas' (one fused
        kernel, `mjxnav.renderer_pallas`: Triton on the GPU, interpreted elsewhere; for
        the columns method with one wall layer, planes and directional lights) or
        'auto', the default ('pallas' where the scene allows it and the default
        backend is a GPU: the same frames, 1.9-2.6x as fast at 8-32k envs on an
        H200, docs/PERFORMANCE.md). Depth, segmentation and LIDAR are the same
        either way.

    Raises:
      ConfigError: bad arguments, or no geom visible. UnknownNameError: unknown camera
        or body names.
      ModelError: a camera that is not a perspective camera given by fovy.
    """
    m = mj_model
    width, height = int(width), int(height)
    if width < 1 or height < 1:
      raise ConfigError(f'renderer: width and height must be >= 1, got {width}x{height}')
    if method not in METHODS:
      raise unknown('render method', method, METHODS)
    if texture_filter not in TEXTURE_FILTERS:
      raise unknown('texture filter', texture_filter, TEXTURE_FILTERS)
    if fog is not None:
      fog = tuple(float(f) for f in fog)
      if len(fog) != 2 or not 0 <= fog[0] < fog[1]:
        raise ConfigError(f'renderer: fog must be (start, end) metres with 0 <= start < '
                          f'end, got {fog}')
    if background is not None:
      background = tuple(float(c) for c in background)
      if len(background) != 3 or not all(0 <= c <= 1 for c in background):
        raise ConfigError(f'renderer: background must be 3 floats in [0, 1] (RGB), got '
                          f'{background}')
    groups = set(int(g) for g in geom_groups)
    if not groups <= set(range(mujoco.mjNGROUP)):
      raise ConfigError(f'renderer: geom_groups must be in 0..{mujoco.mjNGROUP - 1}, got '
                        f'{sorted(groups)}')
    if max_layers < 1:
      raise ConfigError(f'renderer: max_layers must be >= 1, got {max_layers}')
    if shading not in SHADINGS:
      raise unknown('shading', shading, SHADINGS)

    cam = _name_or_id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera, 'camera', m.ncam)
    if hasattr(m, 'cam_projection') and int(m.cam_projection[cam]) != 0:
      raise ModelError(f'renderer: camera {camera!r} is orthographic; only perspective '
                       'cameras are supported')
    if hasattr(m, 'cam_sensorsize') and np.any(np.asarray(m.cam_sensorsize[cam]) > 0):
      raise ModelError(f'renderer: camera {camera!r} is defined by sensorsize/focal; use '
                       'fovy instead')
    tan_half = math.tan(math.radians(float(m.cam_fovy[cam])) / 2)

    excluded = _subtree(m, [_name_or_id(m, mujoco.mjtObj.mjOBJ_BODY, b, 'body', m.nbody)
                            for b in exclude_bodies])
    d0 = mujoco.MjData(m)
    mujoco.mj_forward(m, d0)

    # Visible geoms, grouped by type (the dense caster loops over types).
    vis = []
    n_mesh_faces = 0
    for g in range(m.ngeom):
      typ = int(m.geom_type[g])
      if typ > _MESH or int(m.geom_bodyid[g]) in excluded:
        continue
      if min(max(int(m.geom_group[g]), 0), mujoco.mjNGROUP - 1) not in groups:
        continue
      rgba, _ = _geom_colour(m, g)
      if rgba[3] == 0:
        continue
      if typ == _MESH:
        n_mesh_faces += int(m.mesh_facenum[m.geom_dataid[g]])
      vis.append(g)
    if not vis:
      raise ConfigError('renderer: no geom is visible to this camera: every geom is '
                        'excluded (exclude_bodies), outside geom_groups or transparent')
    if n_mesh_faces > max_mesh_faces:
      raise ConfigError(f'renderer: the visible meshes have {n_mesh_faces} triangles, more '
                        f'than max_mesh_faces={max_mesh_faces} (meshes are cast by brute '
                        'force); raise the limit, or hide them with exclude_bodies or '
                        'geom_groups')
    vis.sort(key=lambda g: (int(m.geom_type[g]), g))
    vidx = {g: i for i, g in enumerate(vis)}

    # Wall boxes for the columns method: z-aligned boxes that stay put (static) or move
    # only as mocap bodies (assumed to stay z-aligned).
    col = [g for g in vis if int(m.geom_type[g]) == _BOX and
           _body_kind(m, int(m.geom_bodyid[g])) in ('static', 'mocap') and
           d0.geom_xmat[g][8] > 1 - 1e-6]
    if method == 'auto':
      cmat = d0.cam_xmat[cam].reshape(3, 3)
      level = cmat[2, 1] > math.cos(math.radians(0.5)) and abs(cmat[2, 0]) < 1e-3
      others = len(vis) - len(col)
      method = 'columns' if len(col) >= 4 and level and others <= 16 else 'dense'
    if method == 'columns' and not col:
      raise ConfigError("renderer: method='columns' needs visible z-aligned boxes on "
                        "static or mocap bodies (walls); this scene has none: use 'dense'")
    if method != 'columns':
      col = []
    col_vis = tuple(vidx[g] for g in col)
    classes = ()
    if col:
      z = np.array([d0.geom_xpos[g][2] for g in col])
      s = np.array([m.geom_size[g][2] for g in col])
      lo, hi = np.round(z - s, 6), np.round(z + s, 6)
      uniq = sorted(set(zip(lo.tolist(), hi.tolist())))
      if len(uniq) <= max_layers:
        # Class c: boxes covering its vertical extent; the nearest of each class per
        # column is a candidate (exact while the camera is within every wall's height).
        classes = tuple(tuple(bool(lo[b] <= cl + 1e-6 and hi[b] >= ch - 1e-6)
                              for b in range(len(col))) for cl, ch in uniq)
      else:
        classes = ('nearest', max_layers)

    # Materials and textures.
    tex_used, tex_index = [], {}
    geom_f = np.zeros((len(vis), _NF), np.float32)
    geom_i = np.zeros((len(vis), _NI), np.int32)
    geom_i[:, _I_TEX] = -1
    for i, g in enumerate(vis):
      typ = int(m.geom_type[g])
      rgba, mat = _geom_colour(m, g)
      size = np.array(m.geom_size[g], np.float64)
      if typ == _HFIELD:
        size = np.array(m.hfield_size[m.geom_dataid[g]][:3], np.float64)
      geom_i[i, _I_TYPE] = typ
      geom_f[i, _F_SIZE:_F_SIZE + 3] = size
      if mat >= 0:
        geom_f[i, _F_EMISSION] = m.mat_emission[mat]
        t = int(np.asarray(m.mat_texid[mat]).reshape(-1)[
            int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
        if t >= 0:
          rep = np.array(m.mat_texrepeat[mat], np.float64)
          uni = bool(m.mat_texuniform[mat])
          mapped = int(m.tex_type[t]) == int(mujoco.mjtTexture.mjTEXTURE_2D) and \
              typ in (_PLANE, _BOX, _HFIELD)
          if not mapped:
            # No mapping we reproduce (curved geoms, cube textures): use its mean colour.
            rgba = rgba.copy()
            rgba[:3] *= _tex_image(m, t).reshape(-1, 3).mean(0)
          else:
            if t not in tex_index:
              tex_index[t] = len(tex_used)
              tex_used.append(t)
            geom_i[i, _I_TEX] = tex_index[t]
            geom_f[i, _F_REP:_F_REP + 2] = rep
            geom_f[i, _F_UNIFORM] = float(uni)
            if typ == _BOX:
              geom_i[i, _I_TEXMODE] = _TEX_BOX
            else:
              # Planes and height fields: s = A0 x + B0, t = A1 y + B1 (local coords), as
              # MuJoCo: explicit coordinates on finite planes, texgen otherwise.
              geom_i[i, _I_TEXMODE] = _TEX_PLANAR
              coef = []
              for k, sign in ((0, 1.0), (1, -1.0)):
                r = rep[k]
                if typ == _PLANE and size[k] > 0:
                  reff = r * size[k] if uni else r
                  coef += [sign * reff / (2 * size[k]), reff / 2]
                else:
                  scl = r if (uni or typ == _PLANE) else r / max(size[k], 1e-15)
                  coef += [sign * 0.5 * scl, -0.5]
              geom_f[i, _F_PLANAR:_F_PLANAR + 4] = coef
      geom_f[i, _F_RGBA:_F_RGBA + 4] = rgba

    levels_all, info = [], []
    max_lev = 1
    offset = 0
    for t in tex_used:
      levs = _mip_pyramid(_tex_image(m, t))
      rows = []
      for lv in levs:
        rows.append((offset, lv.shape[1], lv.shape[0]))
        # Each texel with its right, lower and lower-right neighbours (wrapped, as
        # GL_REPEAT): a bilinear sample is one gather of 4 packed texels, with one index
        # per pixel, instead of 4 gathers whose 4 indices go through device memory.
        quad = [lv, np.roll(lv, -1, axis=1), np.roll(lv, -1, axis=0),
                np.roll(lv, (-1, -1), axis=(0, 1))]
        levels_all.append(np.stack([q.reshape(-1, 3) for q in quad], axis=1))
        offset += lv.shape[0] * lv.shape[1]
      info.append(rows)
      max_lev = max(max_lev, len(levs))
    tex_info = np.zeros((max(len(info), 1), max_lev, 3), np.int32)
    tex_nlev = np.ones((max(len(info), 1),), np.int32)
    for k, rows in enumerate(info):
      tex_info[k, :len(rows)] = rows
      tex_info[k, len(rows):] = rows[-1]
      tex_nlev[k] = len(rows)
    rgb8 = np.round(np.concatenate(levels_all) * 255).astype(np.uint32) if levels_all \
        else np.full((1, 4, 3), 255, np.uint32)
    texels = (rgb8[..., 0] << 16) | (rgb8[..., 1] << 8) | rgb8[..., 2]      # (N, 4)

    # Height fields and meshes.
    hfields, hf_data = [], []
    meshes, mesh_tri = [], []
    for i, g in enumerate(vis):
      typ = int(m.geom_type[g])
      if typ == _HFIELD:
        h = int(m.geom_dataid[g])
        nr, nc = int(m.hfield_nrow[h]), int(m.hfield_ncol[h])
        adr = int(m.hfield_adr[h])
        hf_data.append(np.asarray(m.hfield_data[adr:adr + nr * nc], np.float32).reshape(nr, nc))
        hfields.append((i, nr, nc) + tuple(float(x) for x in m.hfield_size[h]))
      elif typ == _MESH:
        mid = int(m.geom_dataid[g])
        va, fa, fn = int(m.mesh_vertadr[mid]), int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
        vert = np.asarray(m.mesh_vert[va:va + int(m.mesh_vertnum[mid])], np.float32)
        face = np.asarray(m.mesh_face[fa:fa + fn])
        mesh_tri.append(vert[face])
        meshes.append(i)

    # Lights (MuJoCo positions them in their body's frame).
    lights = []
    for l in range(m.nlight):
      typ = int(m.light_type[l]) if hasattr(m, 'light_type') else (
          _DIRECTIONAL if m.light_directional[l] else _SPOT)
      if not m.light_active[l] or typ not in (_SPOT, _DIRECTIONAL, _POINT):
        continue
      if hasattr(m, 'light_mode') and int(m.light_mode[l]) != int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED):
        # mjx.Data has no light poses: a tracking or targeting light is placed as if
        # fixed to its body, where MuJoCo moves it.
        warnings.warn(f'renderer: light {l} has mode {int(m.light_mode[l])} (track or target); '
                      'it is rendered as fixed to its body', stacklevel=2)
      lights.append((typ, int(m.light_bodyid[l]), tuple(map(float, m.light_pos[l])),
                     tuple(map(float, m.light_dir[l])), tuple(map(float, m.light_ambient[l])),
                     tuple(map(float, m.light_diffuse[l])),
                     tuple(map(float, m.light_attenuation[l])), float(m.light_cutoff[l]),
                     float(m.light_exponent[l])))
    hl = None
    if headlight and int(m.vis.headlight.active) != 0:
      hl = (tuple(map(float, m.vis.headlight.ambient)),
            tuple(map(float, m.vis.headlight.diffuse)))
    global_ambient = 0.3 if (not lights and hl is None) else 0.0
    if background is None:
      background = (0.0, 0.0, 0.0)
      for t in range(m.ntex):
        if int(m.tex_type[t]) == int(mujoco.mjtTexture.mjTEXTURE_SKYBOX):
          background = tuple(float(c) for c in _tex_image(m, t).reshape(-1, 3).mean(0))
          break

    r = cls(
        geom_f=jnp.asarray(geom_f), geom_i=jnp.asarray(geom_i),
        vis_geom=jnp.asarray(np.array(vis, np.int32)), texels=jnp.asarray(texels),
        tex_info=jnp.asarray(tex_info), tex_nlev=jnp.asarray(tex_nlev),
        hf_data=tuple(jnp.asarray(h) for h in hf_data),
        mesh_tri=tuple(jnp.asarray(t) for t in mesh_tri),
        width=width, height=height, method=method, camera_id=cam,
        tan_half_fovy=tan_half, vis_ids=tuple(vis),
        vis_types=tuple(int(m.geom_type[g]) for g in vis),
        vis_bodies=tuple(int(m.geom_bodyid[g]) for g in vis),
        body_rootid=tuple(int(b) for b in m.body_rootid),
        site_names=tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or ''
                         for s in range(m.nsite)),
        site_bodyid=tuple(int(b) for b in m.site_bodyid),
        col_vis=col_vis, col_classes=classes, hfields=tuple(hfields),
        meshes=tuple(meshes), lights=tuple(lights), headlight=hl,
        global_ambient=global_ambient, fog=fog, background=background,
        texture_filter=texture_filter, has_textures=bool(tex_used))
    return r.with_shading(shading)

  def with_shading(self, shading: str) -> 'Renderer':
    """This renderer with another `shading` ('xla', 'pallas' or 'auto', see `build`).

    Raises ConfigError for 'pallas' where the scene is outside the fused kernel's scope.
    """
    if shading not in SHADINGS:
      raise unknown('shading', shading, SHADINGS)
    why = renderer_pallas.unsupported(self)
    if shading == 'auto':
      shading = 'pallas' if why is None and jax.default_backend() == 'gpu' else 'xla'
    if shading == 'pallas' and why is not None:
      raise ConfigError(f"renderer: shading='pallas' is not available for this scene: {why}")
    return self.replace(shading=shading)

  # --------------------------------------------------------------------- cameras
  def _pixel_tans(self):
    """Per-column x and per-row y image-plane coordinates (tan units), numpy."""
    w, h, th = self.width, self.height, self.tan_half_fovy
    xs = ((2 * (np.arange(w) + 0.5) / w - 1) * th * w / h).astype(np.float32)
    ys = ((1 - 2 * (np.arange(h) + 0.5) / h) * th).astype(np.float32)
    return xs, ys

  def _level_basis(self, cam_mat):
    """Horizontal forward and right unit vectors (2,) of the levelled camera."""
    # Heading from the view axis; from the camera's x axis when looking nearly straight
    # up or down (x stays horizontal under pure pitch).
    f_from_z = jnp.stack([-cam_mat[0, 2], -cam_mat[1, 2]])
    f_from_x = jnp.stack([-cam_mat[1, 0], cam_mat[0, 0]])
    f = jnp.where(_norm(f_from_z) > 0.2, f_from_z, f_from_x)
    f = f / jnp.maximum(_norm(f), 1e-12)
    return f, jnp.stack([f[1], -f[0]])

  def _column_rays(self, cam_mat):
    """Levelled camera: column directions h (W, 2), slopes k (H, W), dirs (H, W, 3)."""
    xs, ys = self._pixel_tans()
    f, x = self._level_basis(cam_mat)
    norm = np.sqrt(1 + xs.astype(np.float64) ** 2).astype(np.float32)
    hdir = (xs[:, None] * x[None, :] + f[None, :]) / norm[:, None]
    k = jnp.asarray(ys[:, None] / norm[None, :])
    scale = 1.0 / jnp.sqrt(1 + k * k)
    dirs = _vec3(hdir[None, :, 0] * scale, hdir[None, :, 1] * scale, k * scale)
    return hdir, k, dirs, jnp.concatenate([f, jnp.zeros(1)])

  def rays(self, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
    """The camera rays this renderer casts for `data`.

    Returns:
      origin: float32 (3,), the camera position (world frame).
      directions: float32 (H, W, 3), unit, world frame; row 0 is the top of the image.
        For method 'columns' these are the levelled camera's rays (same position and
        yaw, no pitch or roll), which is what that method renders.
    """
    origin = data.cam_xpos[self.camera_id].astype(jnp.float32)
    cam_mat = data.cam_xmat[self.camera_id].reshape(3, 3).astype(jnp.float32)
    if self.method == 'columns':
      return origin, self._column_rays(cam_mat)[2]
    xs, ys = self._pixel_tans()
    v = (xs[None, :, None] * cam_mat[:, 0] + ys[:, None, None] * cam_mat[:, 1] -
         cam_mat[:, 2])
    return origin, _normalize(v)

  # ------------------------------------------------------------------ dense cast
  def _dense(self, o, dirs, xpos, xmat, vis_subset):
    """Nearest hit of rays (P, 3) from o (3,) among visible geoms `vis_subset`.

    Returns (t (P,), vis index (P,) int32, -1 where nothing is hit, mesh normal
    (P, 3) local to the hit mesh or None).
    """
    p = dirs.shape[0]
    best_t = jnp.full((p,), jnp.inf)
    best_i = jnp.full((p,), -1, jnp.int32)
    mesh_n = None
    subset = set(vis_subset)
    for typ in sorted(set(self.vis_types[i] for i in subset)):
      if typ in (_HFIELD, _MESH):
        continue
      idx = [i for i in sorted(subset) if self.vis_types[i] == typ]
      gid = np.array([self.vis_ids[i] for i in idx])
      pos, mat = xpos[gid], xmat[gid]
      size = self.geom_f[np.array(idx), _F_SIZE:_F_SIZE + 3]
      if typ == _SPHERE:   # rotation-free
        t = _hit_sphere((o[None] - pos)[None], dirs[:, None, :], size[None])
      else:
        ol = _to_local(mat, o[None] - pos)                      # (G, 3)
        dl = _to_local(mat[None], dirs[:, None, :])             # (P, G, 3)
        t = _HIT[typ](ol[None], dl, size[None])
      tk, k = _min_argmin(t)
      better = tk < best_t
      best_t = jnp.where(better, tk, best_t)
      if len(idx) == 1:
        best_i = jnp.where(better, idx[0], best_i)
      else:
        best_i = jnp.where(better, jnp.asarray(np.array(idx, np.int32))[k], best_i)
    for hi, (vi, nr, nc, sx, sy, sz, sb) in enumerate(self.hfields):
      if vi not in subset:
        continue
      g = self.vis_ids[vi]
      ol = _to_local(xmat[g], o - xpos[g])
      dl = _to_local(xmat[g][None], dirs)
      t = _hit_hfield(ol, dl, self.hf_data[hi], nr, nc, sx, sy, sz, sb)
      better = t < best_t
      best_t = jnp.where(better, t, best_t)
      best_i = jnp.where(better, vi, best_i)
    for mi, vi in enumerate(self.meshes):
      if vi not in subset:
        continue
      g = self.vis_ids[vi]
      tri = self.mesh_tri[mi]
      v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
      ol = _to_local(xmat[g], o - xpos[g])
      dl = _to_local(xmat[g][None], dirs)
      t = _hit_triangles(ol, dl, v0, e1, e2)
      tk, k = _min_argmin(t)
      better = tk < best_t
      best_t = jnp.where(better, tk, best_t)
      best_i = jnp.where(better, vi, best_i)
      n = _normalize(jnp.cross(e1, e2))[k]
      mesh_n = n if mesh_n is None else jnp.where(better[:, None], n, mesh_n)
    return best_t, best_i, mesh_n

  # ---------------------------------------------------------------- column cast
  def _columns(self, o, hdir, k, xpos, xmat):
    """Walls by image column: hdir (W, 2) column directions, k (H, W) slopes.

    Returns (r (H, W): horizontal distance to the wall hit, inf where none; the
    winning layer (H, W) int32; per layer a dict of per-column (W,) data of its wall).
    """
    gid = np.array([self.vis_ids[i] for i in self.col_vis])
    size = self.geom_f[np.array(self.col_vis), _F_SIZE:_F_SIZE + 3]      # (N, 3)
    c = xpos[gid].astype(jnp.float32)                                    # (N, 3)
    mat = xmat[gid].astype(jnp.float32)
    ex, ey = mat[:, :, 0], mat[:, :, 1]                                  # (N, 3)
    rel = o[None, :2] - c[:, :2]
    olx, oly = _dot(rel, ex[:, :2]), _dot(rel, ey[:, :2])                # (N,)

    def slab(hx, hy, ox, oy, sx, sy):
      """2D slab of column rays (local dirs hx, hy) through footprints (half sizes)."""
      ix, iy = 1.0 / _safe(hx), 1.0 / _safe(hy)
      tx1, tx2 = (-sx - ox) * ix, (sx - ox) * ix
      ty1, ty2 = (-sy - oy) * iy, (sy - oy) * iy
      inx, iny = jnp.minimum(tx1, tx2), jnp.minimum(ty1, ty2)
      outx, outy = jnp.maximum(tx1, tx2), jnp.maximum(ty1, ty2)
      r_in = jnp.maximum(inx, iny)
      r_out = jnp.minimum(outx, outy)
      # Which face: an x face where the x slab is entered last; seen from inside the
      # footprint (r_in < 0) the hit is the exit, an x face where that slab is left first.
      return r_in, r_out, jnp.where(r_in < 0, outx <= outy, inx >= iny)

    # All columns x all walls, reduced straight away (only min/argmin leave the fusion).
    hlx = hdir[:, None, 0] * ex[None, :, 0] + hdir[:, None, 1] * ex[None, :, 1]  # (W, N)
    hly = hdir[:, None, 0] * ey[None, :, 0] + hdir[:, None, 1] * ey[None, :, 1]
    r_in, r_out, _ = slab(hlx, hly, olx, oly, size[:, 0], size[:, 1])
    # Rank by entry distance; from inside a footprint, by the exit (as mj_ray's box test).
    key0 = jnp.where((r_in <= r_out) & (r_out >= 0), jnp.where(r_in >= 0, r_in, r_out),
                     jnp.inf)

    # Candidate walls per column: the nearest entry of each height class (or the K
    # nearest overall when there are too many classes).
    cands = []
    if self.col_classes and self.col_classes[0] == 'nearest':
      key = key0
      for _ in range(min(self.col_classes[1], len(self.col_vis))):
        kmin, j = _min_argmin(key)
        cands.append((kmin, j))
        key = jnp.where(jnp.arange(key.shape[1])[None] == j[:, None], jnp.inf, key)
    else:
      for mask in self.col_classes:
        key = key0 if all(mask) else jnp.where(jnp.asarray(np.array(mask)), key0, jnp.inf)
        cands.append(_min_argmin(key))

    oz = o[2]
    ik = 1.0 / _safe(k)
    best_r = jnp.full(k.shape, jnp.inf)
    best_l = jnp.zeros(k.shape, jnp.int32)
    layers = []
    for li, (kmin, j) in enumerate(cands):
      # Recompute the chosen wall's slab per column (cheaper than gathering from the
      # (W, N) intermediates, which then never need to be stored).
      exj, eyj = ex[j], ey[j]                                            # (W, 3)
      hx, hy = _dot(hdir, exj[:, :2]), _dot(hdir, eyj[:, :2])
      ri, ro, xface = slab(hx, hy, olx[j], oly[j], size[j, 0], size[j, 1])
      ok_col = jnp.isfinite(kmin)
      zc = c[j, 2]
      zlo, zhi = zc - size[j, 2] - oz, zc + size[j, 2] - oz               # (W,)
      rz1, rz2 = zlo * ik, zhi * ik                                      # (H, W)
      rzmin, rzmax = jnp.minimum(rz1, rz2), jnp.maximum(rz1, rz2)
      ent = jnp.maximum(ri, rzmin)
      ext = jnp.minimum(ro, rzmax)
      ok = ok_col & (ent <= ext) & (ext >= 0)
      inside = ent < 0          # the camera is inside the wall: the hit is its exit
      r = jnp.where(inside, ext, ent)
      rr = jnp.where(ok, r, jnp.inf)
      better = rr < best_r
      best_r = jnp.where(better, rr, best_r)
      best_l = jnp.where(better, li, best_l)
      side = jnp.where(inside, ro <= rzmax, ri >= rzmin)
      layers.append(dict(j=j, r=r, side=side, inside=inside, xface=xface, olx=olx[j], oly=oly[j],
                         hlx=hx, hly=hy, ex=exj, ey=eyj, cz=zc, ri=ri, ro=ro, ok=ok_col,
                         zlo=zlo, zhi=zhi))
    return best_r, best_l, layers

  def _wall_records(self, o, k, best_l, layers, table):
    """Surface records (H*W pixels) of the walls hit in the column cast."""
    oz = o[2]
    rec = None
    for li, L in enumerate(layers):
      row = table[jnp.asarray(np.array(self.col_vis, np.int32))[L['j']]]  # (W, C)
      size = row[:, _F_SIZE:_F_SIZE + 3]
      r = L['r']                                                           # (H, W)
      xl = L['olx'][None] + r * L['hlx'][None]
      yl = L['oly'][None] + r * L['hly'][None]
      zl = oz + k * r - L['cz'][None]
      side = L['side']
      xface = L['xface'][None]
      ax = jnp.where(side, jnp.where(xface, 0, 1), 2)
      nside = _side_normal(L)                                              # (W, 3)
      # The top (or bottom) faces the camera; from inside, the one the ray leaves by.
      ntop = _vec3(0.0, 0.0, jnp.where(L['inside'], jnp.sign(k), -jnp.sign(k)))
      n = jnp.where(side[..., None], nside[None], ntop)
      pl = _vec3(xl, yl, zl)
      rl = self._material(row[None], pl, size[None], ax)
      rl['n'] = n
      rl['vis'] = jnp.asarray(np.array(self.col_vis, np.int32))[L['j']][None]
      rl = {key: jnp.broadcast_to(v, k.shape + v.shape[2:]).reshape((-1,) + v.shape[2:])
            for key, v in rl.items()}
      if rec is None:
        rec = rl
      else:
        sel = (best_l == li).reshape(-1)
        rec = _select(sel, rl, rec)
    return rec

  # -------------------------------------------------------------------- surfaces
  def _frame_table(self, data):
    """Per-frame geom table (G, 32): static columns, then position (3), rotation (9)."""
    pos = data.geom_xpos[self.vis_geom].astype(jnp.float32)
    mat = data.geom_xmat[self.vis_geom].reshape(-1, 9).astype(jnp.float32)
    return jnp.concatenate([self.geom_f, self.geom_i.astype(jnp.float32), pos, mat], -1)

  def _material(self, row, pl, size, ax):
    """Colour and texture coordinates from table rows (..., C) at local points pl.

    For box faces ax is the face's axis; planes and height fields use the planar map.
    Returns a dict: base (..., 3), emis (...,), tex (...,) int32, s, tq (repeat units),
    ku, kv (repeat units per metre along s and t).
    """
    base = row[..., _F_RGBA:_F_RGBA + 3]
    out = dict(base=base, emis=row[..., _F_EMISSION])
    if not self.has_textures:
      return out
    tex = row[..., _NF + _I_TEX].astype(jnp.int32)
    mode = row[..., _NF + _I_TEXMODE].astype(jnp.int32)
    rep0, rep1 = row[..., _F_REP], row[..., _F_REP + 1]
    uni = row[..., _F_UNIFORM] > 0.5
    # Box faces as MuJoCo maps them: (u, v) = (y, z) on x faces, (x, z) on y faces,
    # (x, y) on z faces; s runs with u, t against v (texture row 0 at the top).
    # texuniform means metric on every face here: one period per 2/texrepeat metres.
    cu = jnp.where(ax == 0, pl[..., 1], pl[..., 0])
    su = jnp.where(ax == 0, size[..., 1], size[..., 0])
    cv = jnp.where(ax == 2, pl[..., 1], pl[..., 2])
    sv = jnp.where(ax == 2, size[..., 1], size[..., 2])
    ku = jnp.where(uni, 1.0, 1.0 / jnp.maximum(su, 1e-9)) * rep0 / 2
    kv = jnp.where(uni, 1.0, 1.0 / jnp.maximum(sv, 1e-9)) * rep1 / 2
    s_box, t_box = ku * (cu + su), kv * (sv - cv)
    a0, b0 = row[..., _F_PLANAR], row[..., _F_PLANAR + 1]
    a1, b1 = row[..., _F_PLANAR + 2], row[..., _F_PLANAR + 3]
    is_box = mode == _TEX_BOX
    out.update(tex=jnp.where(mode == _TEX_NONE, -1, tex),
               s=jnp.where(is_box, s_box, a0 * pl[..., 0] + b0),
               tq=jnp.where(is_box, t_box, a1 * pl[..., 1] + b1),
               ku=jnp.where(is_box, ku, jnp.abs(a0)), kv=jnp.where(is_box, kv, jnp.abs(a1)))
    return out

  def _local_normal(self, typ, pl, size, vidx, mesh_n, types):
    """Normal (P, 3) in the geom frame at local hit points pl; typ (P,) or an int."""
    n = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), pl.shape)
    ax = _argmax3(jnp.abs(pl) / jnp.maximum(size, 1e-9))
    is_ = (lambda t: typ == t) if isinstance(typ, int) else (lambda t: (typ == t)[:, None])
    if _BOX in types:
      n = jnp.where(is_(_BOX), _unit3(ax) * jnp.sign(pl), n)
    if _SPHERE in types:
      n = jnp.where(is_(_SPHERE), pl, n)
    if _ELLIPSOID in types:
      n = jnp.where(is_(_ELLIPSOID), pl / jnp.maximum(size, 1e-9) ** 2, n)
    if _CAPSULE in types:
      axis = jnp.clip(pl[:, 2], -size[:, 1], size[:, 1])
      n = jnp.where(is_(_CAPSULE), pl - _vec3(0.0, 0.0, axis), n)
    if _CYLINDER in types:
      rho = jnp.sqrt(pl[:, 0] ** 2 + pl[:, 1] ** 2)
      cap = jnp.abs(pl[:, 2]) - size[:, 1] > rho - size[:, 0]
      ncyl = jnp.where(cap[:, None], _vec3(0.0, 0.0, jnp.sign(pl[:, 2])),
                       _vec3(pl[:, 0], pl[:, 1], 0.0))
      n = jnp.where(is_(_CYLINDER), ncyl, n)
    if _HFIELD in types:
      for hi, (hvi, nr, nc, sx, sy, sz, sb) in enumerate(self.hfields):
        if isinstance(vidx, int) and vidx != hvi:
          continue
        hz, du, dv = _hf_surface(self.hf_data[hi], nr, nc, sx, sy, pl[:, 0], pl[:, 1])
        dx, dy = 2 * sx / (nc - 1), 2 * sy / (nr - 1)
        ntop = _vec3(-sz * du / dx, -sz * dv / dy, 1.0)
        # Below the surface: on a side, or the bottom of the base.
        below = pl[:, 2] < sz * hz - 1e-4
        rel = _vec3(jnp.abs(pl[:, 0]) / sx, jnp.abs(pl[:, 1]) / sy,
                    jnp.where(pl[:, 2] < 0, -pl[:, 2] / max(sb, 1e-9), 0.0))
        face = _argmax3(rel)
        nside = _unit3(face) * _vec3(jnp.sign(pl[:, 0]), jnp.sign(pl[:, 1]), -1.0)
        nh = jnp.where(below[:, None], nside, ntop)
        n = nh if isinstance(vidx, int) else jnp.where((vidx == hvi)[:, None], nh, n)
    if _MESH in types and mesh_n is not None:
      n = jnp.where(is_(_MESH), mesh_n, n)
    return n, ax

  def _geom_records(self, o, dirs, t, vidx, table, subset, mesh_n):
    """Surface records (P pixels) of the dense hits (t, vidx) among `subset`.

    Up to 4 geoms: a static loop (their parameters are constants, nothing is gathered
    per pixel); more: one row gather per pixel from the frame's geom table.
    """
    tt = jnp.where(vidx >= 0, t, 0.0)
    pw = o[None] + tt[:, None] * dirs
    subset = sorted(subset)
    if len(subset) <= 4:
      rec = None
      for i in subset:
        row = table[i]
        pos, mat = row[_NF + _NI:_NF + _NI + 3], row[_NF + _NI + 3:].reshape(3, 3)
        pl = _to_local(mat[None], pw - pos[None])
        size = jnp.broadcast_to(row[_F_SIZE:_F_SIZE + 3], pl.shape)
        typ = self.vis_types[i]
        n, ax = self._local_normal(typ, pl, size, i, mesh_n, {typ})
        r = self._material(jnp.broadcast_to(row, (pl.shape[0], row.shape[0])), pl, size, ax)
        r['n'] = _unit_normal(_to_world(mat[None], n), {typ})
        rec = r if rec is None else _select(vidx == i, r, rec)
      rec['vis'] = vidx
      return rec
    row = table[jnp.maximum(vidx, 0)]                                   # (P, C)
    pos, mat = row[:, _NF + _NI:_NF + _NI + 3], row[:, _NF + _NI + 3:].reshape(-1, 3, 3)
    pl = _to_local(mat, pw - pos)
    size = row[:, _F_SIZE:_F_SIZE + 3]
    typ = row[:, _NF + _I_TYPE].astype(jnp.int32)
    n, ax = self._local_normal(typ, pl, size, vidx, mesh_n,
                               set(self.vis_types[i] for i in subset))
    rec = self._material(row, pl, size, ax)
    rec['n'] = _unit_normal(_to_world(mat, n), set(self.vis_types[i] for i in subset))
    rec['vis'] = vidx
    return rec

  # -------------------------------------------------------------------- shading
  def _texture(self, s, t, tex, lod):
    """Samples texture `tex` (P,) at (s, t) in repeat units (GL_REPEAT) -> (P, 3)."""
    if self.texture_filter == 'mipmap':
      level = jnp.clip(jnp.floor(lod + 0.5), 0, self.tex_nlev[tex] - 1).astype(jnp.int32)
    else:
      level = jnp.zeros_like(tex)
    if self.tex_info.shape[0] == 1 and self.texture_filter != 'mipmap':
      off, w, h = self.tex_info[0, 0, 0], self.tex_info[0, 0, 1], self.tex_info[0, 0, 2]
    else:
      info = self.tex_info[tex, level]                      # (P, 3)
      off, w, h = info[:, 0], info[:, 1], info[:, 2]
    s = s - jnp.floor(s)
    t = t - jnp.floor(t)

    def unpack(v):
      # Channels by a shift per lane (no stack: see `_vec3`).
      shift = jnp.asarray(np.array([16, 8, 0], np.uint32))
      return ((v[..., None] >> shift) & 255).astype(jnp.float32) * (1.0 / 255.0)

    if self.texture_filter == 'nearest':
      col = jnp.clip((s * w).astype(jnp.int32), 0, w - 1)
      row = jnp.clip((t * h).astype(jnp.int32), 0, h - 1)
      return unpack(self.texels[off + row * w + col, 0])
    x = s * w - 0.5
    y = t * h - 0.5
    x0, y0 = jnp.floor(x), jnp.floor(y)
    c0 = x0.astype(jnp.int32)
    r0 = y0.astype(jnp.int32)
    c0 = jnp.where(c0 < 0, c0 + w, c0)         # x0 >= -1: wrap without a modulo
    r0 = jnp.where(r0 < 0, r0 + h, r0)
    # Bilinear weights in 1/256ths and the blend on packed texels: one uint32 per texel
    # all the way (one gather of the 2x2 block), unpacked to channels once.
    wx = jnp.round((x - x0) * 256).astype(jnp.uint32)
    wy = jnp.round((y - y0) * 256).astype(jnp.uint32)
    quad = self.texels[off + r0 * w + c0]                  # (P, 4)
    top = _lerp_packed(quad[:, 0], quad[:, 1], wx)
    bot = _lerp_packed(quad[:, 2], quad[:, 3], wx)
    return unpack(_lerp_packed(top, bot, wy))

  def _shade(self, data, o, dirs, t, rec, fwd):
    """Colour float32 (P, 3) in [0, 1] from surface records (see `_material`)."""
    hit = rec['vis'] >= 0
    tt = jnp.where(hit, t, 0.0)
    nw = rec['n']                                            # unit (records' contract)
    nw = jnp.where((_dot(nw, dirs) > 0)[:, None], -nw, nw)    # face the camera
    base = rec['base']
    if self.has_textures:
      tex = rec['tex']
      ti = jnp.maximum(tex, 0)
      if self.tex_info.shape[0] == 1:
        w0, h0 = self.tex_info[0, 0, 1], self.tex_info[0, 0, 2]
      else:
        w0, h0 = self.tex_info[ti, 0, 1], self.tex_info[ti, 0, 2]
      dens = jnp.maximum(rec['ku'] * w0, rec['kv'] * h0)
      # Mip level from the pixel footprint (GL-like: major axis, anisotropy <= 4).
      cos = jnp.maximum(-_dot(nw, dirs), 0.25)
      footprint = tt * (2 * self.tan_half_fovy / self.height) / cos
      lod = jnp.log2(jnp.maximum(footprint * dens, 1e-6))
      texel = self._texture(rec['s'], rec['tq'], ti, lod)
      base = jnp.where((tex >= 0)[:, None], base * texel, base)

    # Lambert lighting: emission + sum of (ambient + diffuse max(n.l, 0)) attenuated.
    light = rec['emis'][:, None] + self.global_ambient
    if self.headlight is not None:
      amb, dif = self.headlight
      ndl = jnp.maximum(-_dot(nw, fwd[None]), 0.0)[:, None]
      light = light + jnp.asarray(amb)[None] + jnp.asarray(dif)[None] * ndl
    pw = None
    for typ, body, lpos, ldir, amb, dif, att, cutoff, expo in self.lights:
      bmat = data.xmat[body].reshape(3, 3).astype(jnp.float32)
      ld = _normalize(_to_world(bmat, jnp.asarray(ldir, jnp.float32)))
      if typ == _DIRECTIONAL:
        ndl = jnp.maximum(-_dot(nw, ld[None]), 0.0)
        light = light + jnp.asarray(amb)[None] + jnp.asarray(dif)[None] * ndl[:, None]
        continue
      if pw is None:
        pw = o[None] + tt[:, None] * dirs
      lp = data.xpos[body].astype(jnp.float32) + _to_world(bmat, jnp.asarray(lpos, jnp.float32))
      diff = lp[None] - pw
      dist = _norm(diff)
      lvec = diff / jnp.maximum(dist, 1e-9)[:, None]
      factor = 1.0 / jnp.maximum(att[0] + att[1] * dist + att[2] * dist * dist, 1e-9)
      if typ == _SPOT:
        cs = _dot(-lvec, ld[None])
        inside = cs >= math.cos(math.radians(cutoff))
        factor = factor * jnp.where(inside, jnp.maximum(cs, 0.0) ** expo, 0.0)
      ndl = jnp.maximum(_dot(nw, lvec), 0.0)
      light = light + factor[:, None] * (jnp.asarray(amb)[None] +
                                         jnp.asarray(dif)[None] * ndl[:, None])
    colour = jnp.clip(base * light, 0.0, 1.0)
    bg = jnp.asarray(self.background, jnp.float32)
    if self.fog is not None:
      f0, f1 = self.fog
      a = jnp.clip((tt - f0) / (f1 - f0), 0.0, 1.0)[:, None]
      colour = colour * (1 - a) + bg[None] * a
    return jnp.where(hit[:, None], colour, bg[None])

  # --------------------------------------------------------------------- render
  @property
  def other_vis(self) -> tuple[int, ...]:
    """Visible geoms (indices into vis_ids) that the columns method casts densely."""
    col = set(self.col_vis)
    return tuple(i for i in range(len(self.vis_ids)) if i not in col)

  def _kinematics(self, data):
    """Camera origin (3,), camera rotation (3, 3), geom positions and rotations, f32."""
    return (data.cam_xpos[self.camera_id].astype(jnp.float32),
            data.cam_xmat[self.camera_id].reshape(3, 3).astype(jnp.float32),
            data.geom_xpos.astype(jnp.float32), data.geom_xmat.astype(jnp.float32))

  def _column_cast(self, o, cam_mat, xpos, xmat):
    """The columns method's wall cast: (hdir (W, 2), k (H, W), dirs (P, 3), forward,
    best layer (H, W), layers (see `_columns`), wall depth t (P,))."""
    hdir, k, dirs, fwd = self._column_rays(cam_mat)
    rw, best_l, layers = self._columns(o, hdir, k, xpos, xmat)
    t = (rw * jnp.sqrt(1 + k * k)).reshape(-1)
    return hdir, k, dirs.reshape(-1, 3), fwd, best_l, layers, t

  def _cast_camera(self, data, records: bool = True):
    """(origin, dirs (P, 3), t (P,), surface records or None, forward (3,))."""
    o, cam_mat, xpos, xmat = self._kinematics(data)
    all_vis = range(len(self.vis_ids))
    table = self._frame_table(data) if records else None
    if self.method == 'columns':
      _, k, dirs, fwd, best_l, layers, t = self._column_cast(o, cam_mat, xpos, xmat)
      others = self.other_vis
      rec = None
      if records:
        rec = self._wall_records(o, k, best_l, layers, table)
        rec['vis'] = jnp.where(jnp.isfinite(t), rec['vis'], -1)
      if others:
        td, vd, mesh_n = self._dense(o, dirs, xpos, xmat, others)
        closer = td < t
        t = jnp.where(closer, td, t)
        if records:
          rd = self._geom_records(o, dirs, td, vd, table, others, mesh_n)
          rec = _select(closer, rd, rec)
    else:
      _, dirs = self.rays(data)
      dirs = dirs.reshape(-1, 3)
      fwd = -cam_mat[:, 2]
      t, vi, mesh_n = self._dense(o, dirs, xpos, xmat, all_vis)
      rec = self._geom_records(o, dirs, t, vi, table, all_vis, mesh_n) if records else None
    return o, dirs, t, rec, fwd

  def _fused_inputs(self, data):
    """Depth t (P,), column record (len(COL), W) and frame scalars for the fused
    kernel (`renderer_pallas`), from the same column cast as `_cast_camera`."""
    o, cam_mat, xpos, xmat = self._kinematics(data)
    table = self._frame_table(data)
    hdir, _, dirs, fwd, _, (L,), t = self._column_cast(o, cam_mat, xpos, xmat)
    others = self.other_vis
    if others:
      td, _, _ = self._dense(o, dirs, xpos, xmat, others)
      t = jnp.where(td < t, td, t)
    row = table[jnp.asarray(np.array(self.col_vis, np.int32))[L['j']]]       # (W, C)
    mode = row[:, _NF + _I_TEXMODE]
    nside = _side_normal(L)                                                # (W, 3)
    fields = dict(
        ok=L['ok'], ri=L['ri'], ro=L['ro'], zlo=L['zlo'], zhi=L['zhi'], olx=L['olx'],
        oly=L['oly'], hlx=L['hlx'], hly=L['hly'], cz=L['cz'], xface=L['xface'],
        nsx=nside[:, 0], nsy=nside[:, 1], nsz=nside[:, 2], hx=hdir[:, 0], hy=hdir[:, 1],
        r=row[:, _F_RGBA], g=row[:, _F_RGBA + 1], b=row[:, _F_RGBA + 2],
        emis=row[:, _F_EMISSION],
        tex=jnp.where(mode == _TEX_NONE, -1.0, row[:, _NF + _I_TEX]),
        sx=row[:, _F_SIZE], sy=row[:, _F_SIZE + 1], sz=row[:, _F_SIZE + 2],
        rep0=row[:, _F_REP], rep1=row[:, _F_REP + 1], uni=row[:, _F_UNIFORM])
    width = self.width
    col = jnp.stack([jnp.broadcast_to(jnp.asarray(fields[n], jnp.float32), (width,))
                     for n in renderer_pallas.COL])
    env = [o, fwd]
    for typ, body, lpos, ldir, *_ in self.lights:
      bmat = data.xmat[body].reshape(3, 3).astype(jnp.float32)
      env.append(_normalize(_to_world(bmat, jnp.asarray(ldir, jnp.float32))))
    for i in others:
      pr = table[i]
      mode = pr[_NF + _I_TEXMODE]
      plane = dict(r=pr[_F_RGBA], g=pr[_F_RGBA + 1], b=pr[_F_RGBA + 2],
                   emis=pr[_F_EMISSION], tex=jnp.where(mode == _TEX_NONE, -1.0, pr[_NF + _I_TEX]),
                   a0=pr[_F_PLANAR], b0=pr[_F_PLANAR + 1], a1=pr[_F_PLANAR + 2],
                   b1=pr[_F_PLANAR + 3], size0=pr[_F_SIZE], size1=pr[_F_SIZE + 1])
      pos, mat = pr[_NF + _NI:_NF + _NI + 3], pr[_NF + _NI + 3:]     # mat row-major
      plane.update(px=pos[0], py=pos[1], pz=pos[2],
                   **{f'm{a}{b}': mat[3 * a + b] for a in range(3) for b in range(3)})
      env.append(jnp.stack([jnp.asarray(plane[n], jnp.float32) for n in renderer_pallas.PLANE]))
    return t, col, jnp.concatenate(env)

  def render(self, data: mjx.Data, segmentation: bool = False):
    """Renders the camera's view of one `mjx.Data` (vmap for a batch).

    Args:
      data: the state (needs geom_xpos/xmat, cam_xpos/xmat, xpos/xmat: kinematics).
      segmentation: also return the geom id of each pixel.

    Returns:
      rgb: uint8 (H, W, 3), row 0 at the top.
      depth: float32 (H, W), distance along each pixel's unit ray (metres), inf where
        nothing is hit.
      geom_id (only if segmentation): int32 (H, W), model geom id, -1 where none.
    """
    hw = (self.height, self.width)
    if self.shading == 'pallas' and not segmentation:
      t, col, env = self._fused_inputs(data)
      return renderer_pallas.shade(self, col, env), t.reshape(hw)
    o, dirs, t, rec, fwd = self._cast_camera(data)
    colour = self._shade(data, o, dirs, t, rec, fwd)
    rgb = jnp.round(colour * 255.0).astype(jnp.uint8).reshape(hw + (3,))
    depth = t.reshape(hw).astype(jnp.float32)
    if segmentation:
      vi = rec['vis']
      seg = jnp.where(vi >= 0, self.vis_geom[jnp.maximum(vi, 0)], -1).reshape(hw)
      return rgb, depth, seg.astype(jnp.int32)
    return rgb, depth

  def depth(self, data: mjx.Data) -> jax.Array:
    """Depth only (float32 (H, W), inf where nothing is hit), skipping all shading."""
    t = self._cast_camera(data, records=False)[2]
    return t.reshape(self.height, self.width).astype(jnp.float32)

  # ---------------------------------------------------------------------- lidar
  def lidar_geoms(self, site: str | int) -> tuple[int, ...]:
    """Model geom ids a LIDAR at `site` sees: visible geoms off the site's robot."""
    s = self._site_id(site)
    root = self.body_rootid[self.site_bodyid[s]]
    keep = [i for i, b in enumerate(self.vis_bodies)
            if root == 0 or self.body_rootid[b] != root]
    return tuple(self.vis_ids[i] for i in keep)

  def _site_id(self, site) -> int:
    if isinstance(site, (int, np.integer)):
      if not 0 <= int(site) < len(self.site_names):
        raise ConfigError(f'lidar: site id {int(site)} out of range: the model has '
                          f'{len(self.site_names)}')
      return int(site)
    if site not in self.site_names:
      raise unknown('site', site, [n for n in self.site_names if n])
    return self.site_names.index(site)

  def lidar(self, data: mjx.Data, site: str | int, n_rays: int = 360,
            max_range: float = 3.5, fov: float = 2 * math.pi,
            min_range: float = 0.0) -> jax.Array:
    """A planar range scan from `site` (vmap for a batch).

    Rays lie in the site's xy-plane at `lidar_angles(n_rays, fov)` (a full circle starts
    along the site's +x, counter-clockwise). The robot does not see itself: geoms in
    the subtree of the site's root body are skipped (as are invisible geoms, see
    `Renderer.build`).

    Returns:
      float32 (n_rays,): range in metres, clipped to [min_range, max_range];
      max_range where nothing is hit within it.
    """
    if not 0 <= min_range < max_range:
      raise ConfigError(f'lidar: need 0 <= min_range < max_range, got {min_range}, '
                        f'{max_range}')
    s = self._site_id(site)
    ang = lidar_angles(n_rays, fov)
    local = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1).astype(np.float32)
    smat = data.site_xmat[s].reshape(3, 3).astype(jnp.float32)
    dirs = _to_world(smat[None], jnp.asarray(local))
    o = data.site_xpos[s].astype(jnp.float32)
    keep = set(self.lidar_geoms(site))
    subset = [i for i, g in enumerate(self.vis_ids) if g in keep]
    if not subset:
      return jnp.full((n_rays,), max_range, jnp.float32)
    t = self._dense(o, dirs, data.geom_xpos.astype(jnp.float32),
                    data.geom_xmat.astype(jnp.float32), subset)[0]
    return jnp.clip(jnp.where(jnp.isfinite(t), t, max_range), min_range,
                    max_range).astype(jnp.float32)

  # ------------------------------------------------------------------ reporting
  def describe(self) -> str:
    """One paragraph: method, geoms by type, wall boxes, layers, ray tests per frame."""
    counts = {}
    for t in self.vis_types:
      counts[_TYPE_NAMES[t]] = counts.get(_TYPE_NAMES[t], 0) + 1
    n = self.width * self.height
    tests = self.tests_per_frame()
    geoms = ', '.join(f'{v} {k}' for k, v in sorted(counts.items()))
    s = (f'{self.width}x{self.height} {self.method}; visible geoms: {geoms or "none"}; ')
    if self.method == 'columns':
      layers = (self.col_classes[1] if self.col_classes[0] == 'nearest'
                else len(self.col_classes))
      s += (f'{len(self.col_vis)} wall boxes cast per column ({self.width} 2D rays), '
            f'{layers} candidate layer(s) per pixel; ')
    s += f'~{tests} ray-primitive tests per frame ({tests / n:.1f} per pixel)'
    return s

  def tests_per_frame(self) -> int:
    """Ray-primitive tests per frame (height-field cells and mesh triangles counted)."""
    n = self.width * self.height
    col = set(self.col_vis)
    dense = 0
    for i, t in enumerate(self.vis_types):
      if i in col:
        continue
      if t == _MESH:
        dense += int(self.mesh_tri[self.meshes.index(i)].shape[0])
      elif t == _HFIELD:
        _, nr, nc = self.hfields[[h[0] for h in self.hfields].index(i)][:3]
        dense += nr + nc   # worst-case cells walked
      else:
        dense += 1
    total = n * dense
    if self.method == 'columns':
      layers = (self.col_classes[1] if self.col_classes[0] == 'nearest'
                else len(self.col_classes))
      # One pass over the walls per column and layer, then one 3D test per pixel and layer.
      total += self.width * len(self.col_vis) * layers + n * layers
    return int(total)
