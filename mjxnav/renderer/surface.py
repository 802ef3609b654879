"""Surface records at the dense cast's hits: normals per geom type, and materials.

A record (see `shade`) holds per pixel what shading needs of the surface it hit.
`geom_records` makes them for `cast.nearest_hit`'s hits; walls cast by image column
get theirs from `columns.wall_records`.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjxnav.renderer import cast, ops, shade
from mjxnav.renderer.scene import (BOX, CAPSULE, CYLINDER, ELLIPSOID, HFIELD, MESH, PLANE,
                                   SPHERE, Rows)

# Geom types whose local normals (`local_normal`) are already unit vectors.
_UNIT_NORMAL_TYPES = frozenset({PLANE, BOX, MESH})


def _unit_normal(n, types):
  """n (P, 3) normalised, unless every geom type in `types` gives unit normals: XLA
  does not duplicate a per-pixel divide into its several users, it stores it."""
  return n if set(types) <= _UNIT_NORMAL_TYPES else ops.normalize(n)


def _hfield_normal(hf, pl):
  """Normal (P, 3) of height field `hf` at local points pl (P, 3) on its surface."""
  sx, sy, sz, sb = hf.size
  nr, nc = hf.data.shape
  hz, du, dv = cast.hf_surface(hf.data, nr, nc, sx, sy, pl[:, 0], pl[:, 1])
  dx, dy = 2 * sx / (nc - 1), 2 * sy / (nr - 1)
  ntop = ops.vec3(-sz * du / dx, -sz * dv / dy, 1.0)
  # Below the surface: on a side, or the bottom of the base.
  below = pl[:, 2] < sz * hz - 1e-4
  rel = ops.vec3(jnp.abs(pl[:, 0]) / sx, jnp.abs(pl[:, 1]) / sy,
                 jnp.where(pl[:, 2] < 0, -pl[:, 2] / max(sb, 1e-9), 0.0))
  face = ops.argmax3(rel)
  nside = ops.unit3(face) * ops.vec3(jnp.sign(pl[:, 0]), jnp.sign(pl[:, 1]), -1.0)
  return jnp.where(below[:, None], nside, ntop)


def local_normal(scene, typ, pl, size, vidx, mesh_n, types):
  """Normal (P, 3) in the geom frame at local hit points pl (P, 3), not normalised.

  typ: the geom type, an int or per pixel (P,); vidx: the visible geom index, an int
  or (P,); size (P, 3); mesh_n (P, 3): the dense cast's mesh normals (or None);
  types: the geom types that can occur (only those are evaluated). Returns the normal
  and, for boxes, the face's axis (P,) int32.
  """
  n = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), pl.shape)
  ax = ops.argmax3(jnp.abs(pl) / jnp.maximum(size, 1e-9))
  is_ = (lambda t: typ == t) if isinstance(typ, int) else (lambda t: (typ == t)[:, None])
  if BOX in types:
    n = jnp.where(is_(BOX), ops.unit3(ax) * jnp.sign(pl), n)
  if SPHERE in types:
    n = jnp.where(is_(SPHERE), pl, n)
  if ELLIPSOID in types:
    n = jnp.where(is_(ELLIPSOID), pl / jnp.maximum(size, 1e-9) ** 2, n)
  if CAPSULE in types:
    axis = jnp.clip(pl[:, 2], -size[:, 1], size[:, 1])
    n = jnp.where(is_(CAPSULE), pl - ops.vec3(0.0, 0.0, axis), n)
  if CYLINDER in types:
    rho = jnp.sqrt(pl[:, 0] ** 2 + pl[:, 1] ** 2)
    cap = jnp.abs(pl[:, 2]) - size[:, 1] > rho - size[:, 0]
    ncyl = jnp.where(cap[:, None], ops.vec3(0.0, 0.0, jnp.sign(pl[:, 2])),
                     ops.vec3(pl[:, 0], pl[:, 1], 0.0))
    n = jnp.where(is_(CYLINDER), ncyl, n)
  if HFIELD in types:
    for hf in scene.hfields:
      if isinstance(vidx, int) and vidx != hf.vis:
        continue
      nh = _hfield_normal(hf, pl)
      n = nh if isinstance(vidx, int) else jnp.where((vidx == hf.vis)[:, None], nh, n)
  if MESH in types and mesh_n is not None:
    n = jnp.where(is_(MESH), mesh_n, n)
  return n, ax


def geom_records(r, o, dirs, t, vidx, table, subset, mesh_n) -> dict:
  """Surface records (P pixels) of the dense hits t (P,), vidx (P,) among visible
  geoms `subset`, rays from o (3,) along dirs (P, 3); table: the `frame_table`.

  Up to 4 geoms: a static loop (their parameters are constants, nothing is gathered
  per pixel); more: one row gather per pixel from the frame's geom table.
  """
  scene = r.scene
  tt = jnp.where(vidx >= 0, t, 0.0)
  pw = o[None] + tt[:, None] * dirs
  subset = sorted(subset)
  if len(subset) <= 4:
    rec = None
    for i in subset:
      row = Rows(table[i])
      pos, mat = row.pos, row.mat
      pl = ops.to_local(mat[None], pw - pos[None])
      size = jnp.broadcast_to(row.size, pl.shape)
      typ = scene.geoms.types[i]
      n, ax = local_normal(scene, typ, pl, size, i, mesh_n, {typ})
      rows = Rows(jnp.broadcast_to(row.a, (pl.shape[0], row.a.shape[0])))
      rg = shade.material(rows, pl, size, ax, r.has_textures)
      rg['n'] = _unit_normal(ops.to_world(mat[None], n), {typ})
      rec = rg if rec is None else ops.select(vidx == i, rg, rec)
    rec['vis'] = vidx
    return rec
  row = Rows(table[jnp.maximum(vidx, 0)])                             # (P, ROW)
  pos, mat = row.pos, row.mat
  pl = ops.to_local(mat, pw - pos)
  size = row.size
  typ = row.type.astype(jnp.int32)
  types = set(scene.geoms.types[i] for i in subset)
  n, ax = local_normal(scene, typ, pl, size, vidx, mesh_n, types)
  rec = shade.material(row, pl, size, ax, r.has_textures)
  rec['n'] = _unit_normal(ops.to_world(mat, n), types)
  rec['vis'] = vidx
  return rec
