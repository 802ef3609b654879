"""Ray casting against geoms: free, pure functions per primitive, and the dense cast.

The primitives take the ray in the geom's local frame, o (..., 3) and unit d (..., 3),
and the geom size (..., 3), broadcast against each other; they return the distance
along the ray to the first surface hit at t >= 0, inf if none (as `mujoco.mj_ray`,
which they mirror; discriminants are formed from the ray's closest approach, which
keeps float32 accurate far from the geom). `HIT` maps geom types to them; height
fields and meshes, which need their data, have their own (`hit_hfield`,
`hit_triangles`). `nearest_hit` casts many rays against a scene's visible geoms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.renderer import ops
from mjxnav.renderer.scene import (BOX, CAPSULE, CYLINDER, ELLIPSOID, HFIELD, MESH, PLANE,
                                   SPHERE, HField, Scene)


# -------------------------------------------------------------------- primitives
def hit_plane(o, d, size):
  """Front side of the z = 0 plane, within |x| <= size[0], |y| <= size[1] (0: infinite)."""
  t = -o[..., 2] / ops.safe(d[..., 2])
  p0 = o[..., 0] + t * d[..., 0]
  p1 = o[..., 1] + t * d[..., 1]
  ok = (d[..., 2] < -1e-15) & (t >= 0)
  ok &= (size[..., 0] <= 0) | (jnp.abs(p0) <= size[..., 0])
  ok &= (size[..., 1] <= 0) | (jnp.abs(p1) <= size[..., 1])
  return jnp.where(ok, t, jnp.inf)


def _sphere_roots(o, d, r):
  """`ops.first_root`'s (t, t0, t1) of a sphere of radius r about the origin."""
  b = ops.dot(o, d)
  q = o - b[..., None] * d
  return ops.first_root(b, r * r - ops.dot(q, q))


def hit_sphere(o, d, size):
  """Sphere of radius size[0] about the origin."""
  return _sphere_roots(o, d, size[..., 0])[0]


def _cyl_side(o, d, r, h):
  """Round side of a z-axis cylinder of radius r, half-height h (first root, as mj_ray)."""
  a = d[..., 0] ** 2 + d[..., 1] ** 2
  a_safe = jnp.maximum(a, 1e-30)
  b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
  qx = o[..., 0] - b / a_safe * d[..., 0]
  qy = o[..., 1] - b / a_safe * d[..., 1]
  disc = a * (r * r - qx * qx - qy * qy)
  t, _, _ = ops.first_root(b, jnp.where(a > 1e-30, disc, -1.0), a_safe)
  return jnp.where(jnp.abs(o[..., 2] + t * d[..., 2]) <= h, t, jnp.inf)


def hit_capsule(o, d, size):
  """z-axis capsule: radius size[0], cylinder half-length size[1]."""
  r, h = size[..., 0], size[..., 1]
  t = _cyl_side(o, d, r, h)
  for sign in (1.0, -1.0):
    c = ops.vec3(0.0, 0.0, sign * h)
    _, t0, t1 = _sphere_roots(o - c, d, r)
    for ti in (t0, t1):
      z = o[..., 2] + ti * d[..., 2]
      cap = (z >= h) if sign > 0 else (z <= -h)
      t = jnp.where((ti >= 0) & cap & (ti < t), ti, t)
  return t


def hit_ellipsoid(o, d, size):
  """Axis-aligned ellipsoid of semi-axes size."""
  s = 1.0 / size
  os_, ds = o * s, d * s
  a = ops.dot(ds, ds)
  b = ops.dot(os_, ds)
  q = os_ - (b / a)[..., None] * ds
  return ops.first_root(b, a * (1.0 - ops.dot(q, q)), a)[0]


def hit_cylinder(o, d, size):
  """z-axis cylinder: radius size[0], half-height size[1], with its two caps."""
  r, h = size[..., 0], size[..., 1]
  t = _cyl_side(o, d, r, h)
  inv = 1.0 / ops.safe(d[..., 2])
  for sign in (1.0, -1.0):
    tc = (sign * h - o[..., 2]) * inv
    px = o[..., 0] + tc * d[..., 0]
    py = o[..., 1] + tc * d[..., 1]
    ok = (tc >= 0) & (px * px + py * py <= r * r) & (jnp.abs(d[..., 2]) > 1e-15)
    t = jnp.where(ok & (tc < t), tc, t)
  return t


def slab(o, d, lo, hi):
  """Entry and exit distances of a ray through the box [lo, hi] (per axis)."""
  inv = 1.0 / ops.safe(d)
  t1 = (lo - o) * inv
  t2 = (hi - o) * inv
  return ops.max3(jnp.minimum(t1, t2)), ops.min3(jnp.maximum(t1, t2))


def hit_box(o, d, size):
  """Box of half-sizes size; from inside, its exit (as mj_ray)."""
  tmin, tmax = slab(o, d, -size, size)
  ok = (tmin <= tmax) & (tmax >= 0)
  return jnp.where(ok, jnp.where(tmin >= 0, tmin, tmax), jnp.inf)


# Geom type -> intersection of the analytic primitives (as mjx/_src/ray.py).
HIT = {PLANE: hit_plane, SPHERE: hit_sphere, CAPSULE: hit_capsule,
       ELLIPSOID: hit_ellipsoid, CYLINDER: hit_cylinder, BOX: hit_box}


def hit_triangles(o, d, v0, e1, e2):
  """Moller-Trumbore, double-sided (as mj_ray): o (3,), d (P, 3), triangles (F, 3).

  Returns t (P, F), inf where the ray misses.
  """
  pvec = jnp.cross(d[:, None, :], e2[None, :, :])                 # (P, F, 3)
  det = ops.dot(e1[None], pvec)
  inv = 1.0 / ops.safe(det)
  tvec = o[None, :] - v0                                          # (F, 3)
  u = ops.dot(tvec[None], pvec) * inv
  qvec = jnp.cross(tvec, e1)                                      # (F, 3)
  v = ops.dot(d[:, None, :], qvec[None]) * inv
  t = ops.dot(e2, qvec)[None] * inv
  ok = (jnp.abs(det) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
  return jnp.where(ok, t, jnp.inf)


# ------------------------------------------------------------------ height fields
def hf_surface(h, nrow, ncol, sx, sy, x, y):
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


def _hf_cell_hit(h, sz, o, d, gx0, gy0, gdx, gdy, cx, cy, t0, t1):
  """First hit in [t0, t1] of rays (P,) with the two triangles of cells (cx, cy)."""
  eps = 1e-5
  h00, h10 = h[cy, cx], h[cy, cx + 1]
  h01, h11 = h[cy + 1, cx], h[cy + 1, cx + 1]
  u0, v0 = gx0 - cx, gy0 - cy
  best = jnp.full(cx.shape, jnp.inf)
  for a1, a2, in_tri in ((h10 - h00, h11 - h10, lambda u, v: u >= v - 1e-6),
                         (h11 - h01, h01 - h00, lambda u, v: v >= u - 1e-6)):
    den = d[:, 2] - sz * (a1 * gdx + a2 * gdy)
    num = sz * (h00 + a1 * u0 + a2 * v0) - o[2]
    t = num / ops.safe(den)
    u, v = u0 + t * gdx, v0 + t * gdy
    ok = (t >= t0 - eps) & (t <= t1 + eps) & (t >= 0) & in_tri(u, v)
    ok &= (u >= -1e-4) & (u <= 1 + 1e-4) & (v >= -1e-4) & (v <= 1 + 1e-4)
    ok &= jnp.abs(den) > 1e-15
    best = jnp.where(ok & (t < best), t, best)
  return best


def _hf_walk(h, nrow, ncol, sx, sy, sz, o, d, tmin, tmax, inside, t_enter):
  """First surface hit t (P,) of the rays inside the solid's box (tmin, tmax: their
  entry and exit) that did not enter through its side (t_enter inf), walked cell by
  cell from t = max(tmin, 0): a 2D DDA over the grid, vectorised over rays; the loop
  ends when every ray has hit or left."""
  dx, dy = 2 * sx / (ncol - 1), 2 * sy / (nrow - 1)
  gx0, gy0 = (o[0] + sx) / dx, (o[1] + sy) / dy          # grid coordinates at t = 0
  gdx, gdy = d[:, 0] / dx, d[:, 1] / dy                  # per unit t
  ts = jnp.maximum(tmin, 0.0)
  cx = jnp.clip(jnp.floor(gx0 + ts * gdx), 0, ncol - 2).astype(jnp.int32)
  cy = jnp.clip(jnp.floor(gy0 + ts * gdy), 0, nrow - 2).astype(jnp.int32)
  stepx = jnp.where(gdx > 0, 1, -1).astype(jnp.int32)
  stepy = jnp.where(gdy > 0, 1, -1).astype(jnp.int32)
  igx = 1.0 / ops.safe(gdx)
  igy = 1.0 / ops.safe(gdy)
  tmx = jnp.where(jnp.abs(gdx) < 1e-12, jnp.inf, (cx + (gdx > 0) - gx0) * igx)
  tmy = jnp.where(jnp.abs(gdy) < 1e-12, jnp.inf, (cy + (gdy > 0) - gy0) * igy)
  tdx, tdy = jnp.abs(igx), jnp.abs(igy)
  active = inside & jnp.isinf(t_enter)

  def cond(state):
    step, _, _, _, _, _, _, active = state
    return (step < (nrow + ncol)) & jnp.any(active)

  def body(state):
    step, cx, cy, tmx, tmy, tcur, thit, active = state
    tnext = jnp.minimum(jnp.minimum(tmx, tmy), tmax)
    t = _hf_cell_hit(h, sz, o, d, gx0, gy0, gdx, gdy, cx, cy, tcur, tnext)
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
  return jax.lax.while_loop(cond, body, state)[6]


def hit_hfield(o, d, h, nrow, ncol, sx, sy, sz, sb):
  """Ray vs MuJoCo height field in its local frame: o (3,), d (P, 3) -> t (P,).

  The solid is the base box z in [-sb, 0] under the triangulated surface z = sz * h
  (its sides included, as mj_rayHfield): h (nrow, ncol) normalised elevations.
  """
  lo = jnp.array([-sx, -sy, -sb], jnp.float32)
  hi = jnp.array([sx, sy, sz], jnp.float32)
  tmin, tmax = slab(o[None], d, lo, hi)
  inside = (tmin <= tmax) & (tmax >= 0)
  # Entering through a side (or the bottom) below the surface's edge: that is the hit.
  pe = o[None] + jnp.maximum(tmin, 0)[:, None] * d
  he, _, _ = hf_surface(h, nrow, ncol, sx, sy, pe[:, 0], pe[:, 1])
  t_enter = jnp.where(inside & (tmin >= 0) & (pe[:, 2] <= sz * he + 1e-6), tmin, jnp.inf)
  thit = _hf_walk(h, nrow, ncol, sx, sy, sz, o, d, tmin, tmax, inside, t_enter)
  return jnp.minimum(t_enter, thit)


def cast_hfield(hf: HField, o, d):
  """`hit_hfield` of a scene's height field: o (3,), d (P, 3) local -> t (P,)."""
  nrow, ncol = hf.data.shape
  return hit_hfield(o, d, hf.data, nrow, ncol, *hf.size)


# -------------------------------------------------------------------- dense cast
def _keep_nearer(best_t, best_i, t, i):
  """(better, nearest t, its geom index) after a new candidate hit t of geom i."""
  better = t < best_t
  return better, jnp.where(better, t, best_t), jnp.where(better, i, best_i)


def nearest_hit(scene: Scene, o, dirs, xpos, xmat, subset):
  """Nearest hit of rays from o (3,) along dirs (P, 3) among visible geoms `subset`
  (rows of `scene.geoms`), every ray against every geom; xpos (ngeom, 3) and xmat
  (ngeom, 3, 3) float32 are the frame's geom poses.

  Returns (t (P,) float32, inf where nothing is hit; visible geom index (P,) int32, -1
  there; for meshes, the hit triangle's normal (P, 3) in its geom frame, else None).
  """
  geoms = scene.geoms
  p = dirs.shape[0]
  best_t = jnp.full((p,), jnp.inf)
  best_i = jnp.full((p,), -1, jnp.int32)
  mesh_n = None
  subset = set(subset)
  for typ in sorted(set(geoms.types[i] for i in subset)):
    if typ in (HFIELD, MESH):
      continue
    # All geoms of one type at once: (P, G) distances, reduced in their fusion.
    idx = [i for i in sorted(subset) if geoms.types[i] == typ]
    gid = np.array([geoms.model_ids[i] for i in idx])
    pos, mat = xpos[gid], xmat[gid]
    size = geoms.rows.size[np.array(idx)]
    if typ == SPHERE:   # rotation-free
      t = hit_sphere((o[None] - pos)[None], dirs[:, None, :], size[None])
    else:
      ol = ops.to_local(mat, o[None] - pos)                      # (G, 3)
      dl = ops.to_local(mat[None], dirs[:, None, :])             # (P, G, 3)
      t = HIT[typ](ol[None], dl, size[None])
    tk, k = ops.min_argmin(t)
    better = tk < best_t
    best_t = jnp.where(better, tk, best_t)
    vi = idx[0] if len(idx) == 1 else jnp.asarray(np.array(idx, np.int32))[k]
    best_i = jnp.where(better, vi, best_i)
  for hf in scene.hfields:
    if hf.vis not in subset:
      continue
    g = geoms.model_ids[hf.vis]
    ol = ops.to_local(xmat[g], o - xpos[g])
    dl = ops.to_local(xmat[g][None], dirs)
    _, best_t, best_i = _keep_nearer(best_t, best_i, cast_hfield(hf, ol, dl), hf.vis)
  for mesh in scene.meshes:
    if mesh.vis not in subset:
      continue
    g = geoms.model_ids[mesh.vis]
    tri = mesh.tri
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    ol = ops.to_local(xmat[g], o - xpos[g])
    dl = ops.to_local(xmat[g][None], dirs)
    tk, k = ops.min_argmin(hit_triangles(ol, dl, v0, e1, e2))
    better, best_t, best_i = _keep_nearer(best_t, best_i, tk, mesh.vis)
    n = ops.normalize(jnp.cross(e1, e2))[k]
    mesh_n = n if mesh_n is None else jnp.where(better[:, None], n, mesh_n)
  return best_t, best_i, mesh_n
