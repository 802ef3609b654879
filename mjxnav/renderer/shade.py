"""Shading: materials and texture coordinates, texture sampling, lighting, fog.

Colour follows MuJoCo's classic OpenGL renderer where it is well defined: geom or
material rgba times the material's 2D texture, Lambert (diffuse + ambient) lighting
from the model's lights and the headlight, then optional linear fog.

Per-pixel surfaces travel as *records*: dicts of arrays over P pixels, made by
`surface` (and `columns` for walls) with `material`:

  base (P, 3) float32  colour before texture and lighting
  emis (P,) float32    material emission
  n (P, 3) float32     unit world normal
  vis (P,) int32       visible geom index, -1 where nothing is hit
  and where the renderer has textures:
  tex (P,) int32       texture index, -1 where the geom maps none
  s, tq (P,) float32   texture coordinates in repeat units
  ku, kv (P,) float32  repeat units per metre along s and t (for the mip level)
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from mjxnav.renderer import ops
from mjxnav.renderer.scene import DIRECTIONAL, SPOT, TEX_BOX, TEX_NONE, Rows
from mjxnav.renderer.textures import HEIGHT, OFFSET, WIDTH, Textures


# -------------------------------------------------------------------- materials
def material(row: Rows, pl, size, ax, has_textures: bool) -> dict:
  """Colour and texture coordinates of frame-table rows (...) at local points pl.

  pl (..., 3) and size (..., 3) float32; ax (...) int32, for box faces the face's
  axis (planes and height fields use the planar map). Returns the record fields
  base and emis, and with textures tex, s, tq, ku, kv (see the module docstring).
  """
  base = row.rgb
  out = dict(base=base, emis=row.emission)
  if not has_textures:
    return out
  tex = row.texture.astype(jnp.int32)
  mode = row.texmode.astype(jnp.int32)
  rep0, rep1 = row.texrepeat0, row.texrepeat1
  uni = row.texuniform > 0.5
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
  a0, b0, a1, b1 = row.planar
  is_box = mode == TEX_BOX
  out.update(tex=jnp.where(mode == TEX_NONE, -1, tex),
             s=jnp.where(is_box, s_box, a0 * pl[..., 0] + b0),
             tq=jnp.where(is_box, t_box, a1 * pl[..., 1] + b1),
             ku=jnp.where(is_box, ku, jnp.abs(a0)), kv=jnp.where(is_box, kv, jnp.abs(a1)))
  return out


# --------------------------------------------------------------------- textures
def lerp_packed(a, b, w):
  """(a (256 - w) + b w) / 256 per 8-bit channel of packed 0x00RRGGBB uint32 texels,
  w uint32 in [0, 256]. Red and blue blend in one product, green in another: each
  channel has 8 bits of headroom above it, so no channel carries into the next."""
  rb, g = jnp.uint32(0xFF00FF), jnp.uint32(0x00FF00)
  v = 256 - w
  out_rb = (((a & rb) * v + (b & rb) * w) >> 8) & rb
  out_g = (((a & g) * v + (b & g) * w) >> 8) & g
  return out_rb | out_g


def _unpack(v):
  """Packed texels (P,) uint32 -> RGB (P, 3) float32 in [0, 1]."""
  # Channels by a shift per lane (no stack: see `ops.vec3`).
  shift = jnp.asarray(np.array([16, 8, 0], np.uint32))
  return ((v[..., None] >> shift) & 255).astype(jnp.float32) * (1.0 / 255.0)


def sample_texture(textures: Textures, texture_filter: str, s, t, tex, lod):
  """Samples textures `tex` (P,) int32 at (s, t) (P,) in repeat units (GL_REPEAT) ->
  RGB (P, 3) float32; lod (P,) is the mip level's log2 footprint (used by 'mipmap')."""
  info_all = textures.info
  if texture_filter == 'mipmap':
    level = jnp.clip(jnp.floor(lod + 0.5), 0, textures.nlev[tex] - 1).astype(jnp.int32)
  else:
    level = jnp.zeros_like(tex)
  if info_all.shape[0] == 1 and texture_filter != 'mipmap':
    off, w, h = info_all[0, 0, OFFSET], info_all[0, 0, WIDTH], info_all[0, 0, HEIGHT]
  else:
    info = info_all[tex, level]                      # (P, 3): one gather per pixel
    off, w, h = info[:, OFFSET], info[:, WIDTH], info[:, HEIGHT]
  s = s - jnp.floor(s)
  t = t - jnp.floor(t)
  if texture_filter == 'nearest':
    col = jnp.clip((s * w).astype(jnp.int32), 0, w - 1)
    row = jnp.clip((t * h).astype(jnp.int32), 0, h - 1)
    return _unpack(textures.texels[off + row * w + col, 0])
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
  quad = textures.texels[off + r0 * w + c0]                  # (P, 4)
  top = lerp_packed(quad[:, 0], quad[:, 1], wx)
  bot = lerp_packed(quad[:, 2], quad[:, 3], wx)
  return _unpack(lerp_packed(top, bot, wy))


def _textured(r, rec, nw, dirs, tt, base):
  """base (P, 3) times each pixel's texel, on the mip level of its footprint."""
  tex = rec['tex']
  ti = jnp.maximum(tex, 0)
  info = r.scene.textures.info
  if info.shape[0] == 1:
    w0, h0 = info[0, 0, WIDTH], info[0, 0, HEIGHT]
  else:
    w0, h0 = info[ti, 0, WIDTH], info[ti, 0, HEIGHT]
  dens = jnp.maximum(rec['ku'] * w0, rec['kv'] * h0)
  # Mip level from the pixel footprint (GL-like: major axis, anisotropy <= 4).
  cos = jnp.maximum(-ops.dot(nw, dirs), 0.25)
  footprint = tt * (2 * r.tan_half_fovy / r.height) / cos
  lod = jnp.log2(jnp.maximum(footprint * dens, 1e-6))
  texel = sample_texture(r.scene.textures, r.texture_filter, rec['s'], rec['tq'], ti, lod)
  return jnp.where((tex >= 0)[:, None], base * texel, base)


# --------------------------------------------------------------------- lighting
def _light(r, data, o, dirs, tt, nw, emis, fwd):
  """Lambert light (P, 3): emission + sum of (ambient + diffuse max(n.l, 0)) attenuated."""
  light = emis[:, None] + r.global_ambient
  if r.headlight is not None:
    amb, dif = r.headlight
    ndl = jnp.maximum(-ops.dot(nw, fwd[None]), 0.0)[:, None]
    light = light + jnp.asarray(amb)[None] + jnp.asarray(dif)[None] * ndl
  pw = None
  for typ, body, lpos, ldir, amb, dif, att, cutoff, expo in r.lights:
    bmat = data.xmat[body].reshape(3, 3).astype(jnp.float32)
    ld = ops.normalize(ops.to_world(bmat, jnp.asarray(ldir, jnp.float32)))
    if typ == DIRECTIONAL:
      ndl = jnp.maximum(-ops.dot(nw, ld[None]), 0.0)
      light = light + jnp.asarray(amb)[None] + jnp.asarray(dif)[None] * ndl[:, None]
      continue
    if pw is None:
      pw = o[None] + tt[:, None] * dirs
    lp = data.xpos[body].astype(jnp.float32) + ops.to_world(bmat, jnp.asarray(lpos, jnp.float32))
    diff = lp[None] - pw
    dist = ops.norm(diff)
    lvec = diff / jnp.maximum(dist, 1e-9)[:, None]
    factor = 1.0 / jnp.maximum(att[0] + att[1] * dist + att[2] * dist * dist, 1e-9)
    if typ == SPOT:
      cs = ops.dot(-lvec, ld[None])
      inside = cs >= math.cos(math.radians(cutoff))
      factor = factor * jnp.where(inside, jnp.maximum(cs, 0.0) ** expo, 0.0)
    ndl = jnp.maximum(ops.dot(nw, lvec), 0.0)
    light = light + factor[:, None] * (jnp.asarray(amb)[None] +
                                       jnp.asarray(dif)[None] * ndl[:, None])
  return light


def shade(r, data, o, dirs, t, rec, fwd):
  """Colour float32 (P, 3) in [0, 1] of rays from o (3,) along dirs (P, 3) that hit at
  depth t (P,) the surfaces of records `rec`; fwd (3,) is the camera's forward (the
  headlight). r: the Renderer (its shading configuration and textures)."""
  hit = rec['vis'] >= 0
  tt = jnp.where(hit, t, 0.0)
  nw = rec['n']                                            # unit (records' contract)
  nw = jnp.where((ops.dot(nw, dirs) > 0)[:, None], -nw, nw)    # face the camera
  base = rec['base']
  if r.has_textures:
    base = _textured(r, rec, nw, dirs, tt, base)
  light = _light(r, data, o, dirs, tt, nw, rec['emis'], fwd)
  colour = jnp.clip(base * light, 0.0, 1.0)
  bg = jnp.asarray(r.background, jnp.float32)
  if r.fog is not None:
    f0, f1 = r.fog
    a = jnp.clip((tt - f0) / (f1 - f0), 0.0, 1.0)[:, None]
    colour = colour * (1 - a) + bg[None] * a
  return jnp.where(hit[:, None], colour, bg[None])
