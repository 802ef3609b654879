"""The camera: its pixels' rays, one frame's cast and surface records, the XLA render.

Functions take the `Renderer` r (its camera, method and scene) and one `mjx.Data`.
The dense method casts every pixel against every visible geom (`cast.nearest_hit`);
the columns method casts walls by image column (`columns`) and the other visible
geoms densely along the same rays, merged by depth.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.renderer import cast as cast_lib
from mjxnav.renderer import columns, ops, shade, surface
from mjxnav.renderer.scene import HFIELD, MESH, TYPE_NAMES, frame_table


# ------------------------------------------------------------------------- rays
def pixel_tans(r):
  """Per-column x (W,) and per-row y (H,) image-plane coordinates (tan units), numpy
  float32: pixel centres, row 0 at the top."""
  w, h, th = r.width, r.height, r.tan_half_fovy
  xs = ((2 * (np.arange(w) + 0.5) / w - 1) * th * w / h).astype(np.float32)
  ys = ((1 - 2 * (np.arange(h) + 0.5) / h) * th).astype(np.float32)
  return xs, ys


def _level_basis(cam_mat):
  """Horizontal forward and right unit vectors (2,) of the levelled camera."""
  # Heading from the view axis; from the camera's x axis when looking nearly straight
  # up or down (x stays horizontal under pure pitch).
  f_from_z = jnp.stack([-cam_mat[0, 2], -cam_mat[1, 2]])
  f_from_x = jnp.stack([-cam_mat[1, 0], cam_mat[0, 0]])
  f = jnp.where(ops.norm(f_from_z) > 0.2, f_from_z, f_from_x)
  f = f / jnp.maximum(ops.norm(f), 1e-12)
  return f, jnp.stack([f[1], -f[0]])


def column_rays(r, cam_mat):
  """The levelled camera's rays: column directions hdir (W, 2), slopes k (H, W), unit
  directions (H, W, 3) and the horizontal forward (3,), float32."""
  xs, ys = pixel_tans(r)
  f, x = _level_basis(cam_mat)
  norm = np.sqrt(1 + xs.astype(np.float64) ** 2).astype(np.float32)
  hdir = (xs[:, None] * x[None, :] + f[None, :]) / norm[:, None]
  k = jnp.asarray(ys[:, None] / norm[None, :])
  scale = 1.0 / jnp.sqrt(1 + k * k)
  dirs = ops.vec3(hdir[None, :, 0] * scale, hdir[None, :, 1] * scale, k * scale)
  return hdir, k, dirs, jnp.concatenate([f, jnp.zeros(1)])


def rays(r, data):
  """(origin (3,), unit directions (H, W, 3)) the camera casts for `data` (see
  `Renderer.rays`)."""
  origin = data.cam_xpos[r.camera_id].astype(jnp.float32)
  cam_mat = data.cam_xmat[r.camera_id].reshape(3, 3).astype(jnp.float32)
  if r.method == 'columns':
    return origin, column_rays(r, cam_mat)[2]
  xs, ys = pixel_tans(r)
  v = (xs[None, :, None] * cam_mat[:, 0] + ys[:, None, None] * cam_mat[:, 1] -
       cam_mat[:, 2])
  return origin, ops.normalize(v)


# ------------------------------------------------------------------------- cast
def kinematics(r, data):
  """Camera origin (3,), camera rotation (3, 3), geom positions and rotations, f32."""
  return (data.cam_xpos[r.camera_id].astype(jnp.float32),
          data.cam_xmat[r.camera_id].reshape(3, 3).astype(jnp.float32),
          data.geom_xpos.astype(jnp.float32), data.geom_xmat.astype(jnp.float32))


def column_cast(r, o, cam_mat, xpos, xmat):
  """The columns method's wall cast: (hdir (W, 2), k (H, W), dirs (P, 3), forward,
  best layer (H, W), layers (`columns.Layer`), wall depth t (P,))."""
  hdir, k, dirs, fwd = column_rays(r, cam_mat)
  rw, best_l, layers = columns.cast_walls(r, o, hdir, k, xpos, xmat)
  t = (rw * jnp.sqrt(1 + k * k)).reshape(-1)
  return hdir, k, dirs.reshape(-1, 3), fwd, best_l, layers, t


def _cast_columns(r, o, cam_mat, xpos, xmat, table):
  """Walls by column, the other visible geoms densely, merged by depth (records from
  the frame table `table`, none where it is None): (dirs, t, records, forward)."""
  _, k, dirs, fwd, best_l, layers, t = column_cast(r, o, cam_mat, xpos, xmat)
  others = r.other_vis
  rec = None
  if table is not None:
    rec = columns.wall_records(r, o, k, best_l, layers, table)
    rec['vis'] = jnp.where(jnp.isfinite(t), rec['vis'], -1)
  if others:
    td, vd, mesh_n = cast_lib.nearest_hit(r.scene, o, dirs, xpos, xmat, others)
    closer = td < t
    t = jnp.where(closer, td, t)
    if table is not None:
      rd = surface.geom_records(r, o, dirs, td, vd, table, others, mesh_n)
      rec = ops.select(closer, rd, rec)
  return dirs, t, rec, fwd


def _cast_dense(r, data, o, cam_mat, xpos, xmat, table):
  """Every pixel against every visible geom: (dirs, t, records or None, forward)."""
  _, dirs = rays(r, data)
  dirs = dirs.reshape(-1, 3)
  fwd = -cam_mat[:, 2]
  all_vis = range(len(r.scene.geoms.types))
  t, vi, mesh_n = cast_lib.nearest_hit(r.scene, o, dirs, xpos, xmat, all_vis)
  rec = None
  if table is not None:
    rec = surface.geom_records(r, o, dirs, t, vi, table, all_vis, mesh_n)
  return dirs, t, rec, fwd


def cast(r, data, records: bool = True):
  """One frame's camera cast: (origin (3,), dirs (P, 3), depth t (P,), surface records
  (see `shade`) or None without `records`, forward (3,)), P = H * W pixels."""
  o, cam_mat, xpos, xmat = kinematics(r, data)
  table = frame_table(r.scene.geoms, data) if records else None
  if r.method == 'columns':
    dirs, t, rec, fwd = _cast_columns(r, o, cam_mat, xpos, xmat, table)
  else:
    dirs, t, rec, fwd = _cast_dense(r, data, o, cam_mat, xpos, xmat, table)
  return o, dirs, t, rec, fwd


def render(r, data, segmentation: bool):
  """`Renderer.render` shaded by XLA: rgb (H, W, 3) uint8, depth (H, W) float32 and,
  with `segmentation`, model geom ids (H, W) int32."""
  hw = (r.height, r.width)
  o, dirs, t, rec, fwd = cast(r, data)
  colour = shade.shade(r, data, o, dirs, t, rec, fwd)
  rgb = jnp.round(colour * 255.0).astype(jnp.uint8).reshape(hw + (3,))
  depth = t.reshape(hw).astype(jnp.float32)
  if segmentation:
    vi = rec['vis']
    seg = jnp.where(vi >= 0, r.scene.geoms.ids[jnp.maximum(vi, 0)], -1).reshape(hw)
    return rgb, depth, seg.astype(jnp.int32)
  return rgb, depth


def depth(r, data) -> jax.Array:
  """Depth only, float32 (H, W): the cast without surface records or shading."""
  t = cast(r, data, records=False)[2]
  return t.reshape(r.height, r.width).astype(jnp.float32)


# -------------------------------------------------------------------- reporting
def tests_per_frame(r) -> int:
  """Ray-primitive tests per frame (height-field cells and mesh triangles counted)."""
  n = r.width * r.height
  col = set(r.col_vis)
  hfields = {hf.vis: hf for hf in r.scene.hfields}
  meshes = {mesh.vis: mesh for mesh in r.scene.meshes}
  dense = 0
  for i, t in enumerate(r.scene.geoms.types):
    if i in col:
      continue
    if t == MESH:
      dense += int(meshes[i].tri.shape[0])
    elif t == HFIELD:
      dense += sum(hfields[i].data.shape)   # worst-case cells walked: rows + columns
    else:
      dense += 1
  total = n * dense
  if r.method == 'columns':
    layers = columns.n_layers(r.col_classes)
    # One pass over the walls per column and layer, then one 3D test per pixel and layer.
    total += r.width * len(r.col_vis) * layers + n * layers
  return int(total)


def describe(r) -> str:
  """One paragraph: method, geoms by type, wall boxes, layers, ray tests per frame."""
  counts = {}
  for t in r.scene.geoms.types:
    counts[TYPE_NAMES[t]] = counts.get(TYPE_NAMES[t], 0) + 1
  n = r.width * r.height
  tests = tests_per_frame(r)
  geoms = ', '.join(f'{v} {k}' for k, v in sorted(counts.items()))
  s = f'{r.width}x{r.height} {r.method}; visible geoms: {geoms or "none"}; '
  if r.method == 'columns':
    s += (f'{len(r.col_vis)} wall boxes cast per column ({r.width} 2D rays), '
          f'{columns.n_layers(r.col_classes)} candidate layer(s) per pixel; ')
  s += f'~{tests} ray-primitive tests per frame ({tests / n:.1f} per pixel)'
  return s
