"""The columns method's shading as one fused Pallas kernel (`Renderer(shading='pallas')`).

XLA splits the per-pixel chain of `Renderer.render` (wall or floor hit, texture
coordinates, mip level, texel gathers, lighting) into some 30 kernels that pass
~270 kB of intermediates per 64x48 frame through device memory, 30x the frame itself
(docs/PERFORMANCE.md). Here one kernel does that chain per pixel, in registers, from
what the column cast leaves (`fused_inputs`): one record per image column (the wall
it meets, as the XLA path's `columns.cast_walls` finds it) and a few per-frame scalars
(the camera, the floor planes, the lights). It writes only the packed RGB frame.

Scope (checked by `unsupported`): the columns method with one candidate wall layer,
other visible geoms all planes, directional lights (plus the headlight). Anything else
keeps the XLA path. The kernel follows the XLA path's float32 arithmetic step by step:
on the CPU (interpreted) the frames are bit-identical (tests/test_renderer.py). A GPU
compiler may contract multiply-adds differently in the two paths, so there a pixel can
round to a neighbouring level (render_profile.py reports how many).

`shade` lowers to one Triton kernel where the computation is compiled for CUDA and runs
in Pallas's interpreter elsewhere (for tests; about as fast as the XLA path on a CPU).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from mjxnav.renderer import camera, cast, columns, ops
from mjxnav.renderer.scene import DIRECTIONAL, PLANE as PLANE_TYPE, TEX_NONE, Rows, frame_table
from mjxnav.renderer.shade import lerp_packed

__all__ = ['COL', 'PLANE', 'ENV_BASE', 'unsupported', 'fused_inputs', 'shade', 'render']

# Per-column record (rows of the (len(COL), W) column input).
COL = {n: i for i, n in enumerate((
    'ok', 'ri', 'ro', 'zlo', 'zhi', 'olx', 'oly', 'hlx', 'hly', 'cz', 'xface',
    'nsx', 'nsy', 'nsz', 'hx', 'hy',
    'r', 'g', 'b', 'emis', 'tex', 'sx', 'sy', 'sz', 'rep0', 'rep1', 'uni'))}
# Per-frame scalars: the camera origin and forward (3 + 3), each directional light's
# world direction (3 each), then per plane these fields.
PLANE = {n: i for i, n in enumerate((
    'px', 'py', 'pz', 'm00', 'm01', 'm02', 'm10', 'm11', 'm12', 'm20', 'm21', 'm22',
    'r', 'g', 'b', 'emis', 'tex', 'a0', 'b0', 'a1', 'b1', 'size0', 'size1'))}
ENV_BASE = 6
# Rows of one kernel program (a block of ROWS x W pixels; Triton needs a power of 2).
# 8 rather than 16 or 32: on an H200 at 64x48, 8 rows ran 1.50x as fast as 16 at 8,192
# envs and 1.56x at 32,768 (more programs to hide the texture gathers' latency;
# docs/PERFORMANCE.md).
ROWS = 8


def unsupported(r) -> str | None:
  """Why Renderer `r` cannot use the fused kernel, or None if it can."""
  if r.method != 'columns':
    return f"method is {r.method!r}, the kernel needs 'columns'"
  layers = columns.n_layers(r.col_classes)
  if layers != 1:
    return f'{layers} candidate wall layers per pixel, the kernel handles 1'
  if any(r.scene.geoms.types[i] != PLANE_TYPE for i in r.other_vis):
    return 'visible geoms other than wall boxes and planes'
  if any(light.type != DIRECTIONAL for light in r.lights):
    return 'spot or point lights (the kernel shades directional lights and the headlight)'
  w = r.width
  if w & (w - 1):
    return f'image width {w} is not a power of 2 (Triton blocks)'
  return None


def _rint(x):
  """Round half to even, as jnp.round (which has no Triton lowering)."""
  r = jnp.floor(x + 0.5)
  tie = (r - x) == 0.5
  odd = (r - 2.0 * jnp.floor(r * 0.5)) != 0
  return jnp.where(tie & odd, r - 1.0, r)


def _wall(c, e, k, ik, scale, sq):
  """Each pixel's wall (`columns.cast_walls`: its column's wall, hit from the pixel's
  elevation) and the hit's surface record (`columns.wall_records`, `shade.material`
  on box faces). Returns (depth t, the pixel's unit ray (dx, dy, dz), record), each
  field (ROWS, W)."""
  rz1, rz2 = c('zlo') * ik, c('zhi') * ik
  rzmin, rzmax = jnp.minimum(rz1, rz2), jnp.maximum(rz1, rz2)
  ri, ro = c('ri'), c('ro')
  ent = jnp.maximum(ri, rzmin)
  ext = jnp.minimum(ro, rzmax)
  ok = (c('ok') > 0.5) & (ent <= ext) & (ext >= 0)
  inside = ent < 0                                             # the hit is the exit
  rw = jnp.where(inside, ext, ent)
  t_wall = jnp.where(ok, rw, jnp.inf) * sq
  dx, dy, dz = c('hx') * scale, c('hy') * scale, k * scale     # the pixel's unit ray
  xl = c('olx') + rw * c('hlx')
  yl = c('oly') + rw * c('hly')
  zl = e(2) + k * rw - c('cz')
  side = jnp.where(inside, ro <= rzmax, ri >= rzmin)
  xface = c('xface') > 0.5
  ax = jnp.where(side, jnp.where(xface, 0, 1), 2)
  nx = jnp.where(side, c('nsx'), 0.0)
  ny = jnp.where(side, c('nsy'), 0.0)
  nz = jnp.where(side, c('nsz'), jnp.where(inside, jnp.sign(k), -jnp.sign(k)))
  sx, sy, sz = c('sx'), c('sy'), c('sz')
  cu = jnp.where(ax == 0, yl, xl)
  su = jnp.where(ax == 0, sy, sx)
  cv = jnp.where(ax == 2, yl, zl)
  sv = jnp.where(ax == 2, sy, sz)
  uni = c('uni') > 0.5
  ku = jnp.where(uni, 1.0, 1.0 / jnp.maximum(su, 1e-9)) * c('rep0') / 2
  kv = jnp.where(uni, 1.0, 1.0 / jnp.maximum(sv, 1e-9)) * c('rep1') / 2
  s_tex, t_tex = ku * (cu + su), kv * (sv - cv)
  rec = dict(nx=nx, ny=ny, nz=nz, r=c('r'), g=c('g'), b=c('b'), emis=c('emis'),
             tex=c('tex'), s=s_tex, t=t_tex, ku=ku, kv=kv)
  return t_wall, (dx, dy, dz), rec


def _plane(q, o, d):
  """One plane's hit (`cast.hit_plane`) along the pixels' rays d from o, and its
  record from the world hit point (as `surface.geom_records`): (t, record).

  q(name): the plane's scalars (PLANE); o = (ox, oy, oz), d = (dx, dy, dz).
  """
  (ox, oy, oz), (dx, dy, dz) = o, d
  m = [[q(f'm{i}{j}') for j in range(3)] for i in range(3)]
  rx, ry, rz = ox - q('px'), oy - q('py'), oz - q('pz')
  olz = rx * m[0][2] + ry * m[1][2] + rz * m[2][2]
  ol0 = rx * m[0][0] + ry * m[1][0] + rz * m[2][0]
  ol1 = rx * m[0][1] + ry * m[1][1] + rz * m[2][1]
  dl0 = dx * m[0][0] + dy * m[1][0] + dz * m[2][0]
  dl1 = dx * m[0][1] + dy * m[1][1] + dz * m[2][1]
  dl2 = dx * m[0][2] + dy * m[1][2] + dz * m[2][2]
  tp = -olz / ops.safe(dl2)
  p0, p1 = ol0 + tp * dl0, ol1 + tp * dl1
  okp = (dl2 < -1e-15) & (tp >= 0)
  okp &= (q('size0') <= 0) | (jnp.abs(p0) <= q('size0'))
  okp &= (q('size1') <= 0) | (jnp.abs(p1) <= q('size1'))
  tp = jnp.where(okp, tp, jnp.inf)
  tt = jnp.where(jnp.isfinite(tp), tp, 0.0)
  wx, wy, wz = ox + tt * dx - q('px'), oy + tt * dy - q('py'), oz + tt * dz - q('pz')
  pl0 = wx * m[0][0] + wy * m[1][0] + wz * m[2][0]
  pl1 = wx * m[0][1] + wy * m[1][1] + wz * m[2][1]
  return tp, dict(nx=m[0][2], ny=m[1][2], nz=m[2][2], r=q('r'), g=q('g'), b=q('b'),
                  emis=q('emis'), tex=q('tex'), s=q('a0') * pl0 + q('b0'),
                  t=q('a1') * pl1 + q('b1'), ku=jnp.abs(q('a0')), kv=jnp.abs(q('a1')))


def _nearer_plane(e, r, n_planes, d, t, rec):
  """(t, rec) of the nearest plane where it is nearer than the wall (`camera.cast`'s
  merge of the dense cast)."""
  o = (e(0), e(1), e(2))
  tp_best = jnp.full(t.shape, jnp.inf, jnp.float32)
  rec_p = None
  base = ENV_BASE + 3 * len(r.lights)
  for p in range(n_planes):
    q = lambda name, p=p: e(base + p * len(PLANE) + PLANE[name])
    tp, prec = _plane(q, o, d)
    better = tp < tp_best
    tp_best = jnp.where(better, tp, tp_best)
    rec_p = prec if rec_p is None else {kk: jnp.where(better, prec[kk], rec_p[kk])
                                        for kk in rec_p}
  if rec_p is None:
    return t, rec
  closer = tp_best < t
  return (jnp.where(closer, tp_best, t),
          {kk: jnp.where(closer, rec_p[kk], rec[kk]) for kk in rec})


def _texel(r, texels_ref, info_ref, nlev_ref, n_levels, rec, n, d, tt):
  """The packed texel (uint32) of each pixel's texture at its mip level
  (`shade.sample_texture`, the level as `shade.shade` picks it)."""
  f32 = jnp.float32
  (nx, ny, nz), (dx, dy, dz) = n, d
  texi = rec['tex'].astype(jnp.int32)
  ti = jnp.maximum(texi, 0)
  row0 = ti * (n_levels * 3)
  w0 = info_ref[row0 + 1].astype(f32)
  h0 = info_ref[row0 + 2].astype(f32)
  dens = jnp.maximum(rec['ku'] * w0, rec['kv'] * h0)
  cos = jnp.maximum(-(nx * dx + ny * dy + nz * dz), 0.25)
  footprint = tt * (2 * r.tan_half_fovy / r.height) / cos
  lod = jnp.log2(jnp.maximum(footprint * dens, 1e-6))
  if r.texture_filter == 'mipmap':
    top = nlev_ref[ti] - 1
    level = jnp.clip(jnp.floor(lod + 0.5), 0, top.astype(f32)).astype(jnp.int32)
  else:
    level = jnp.zeros_like(ti)
  row = row0 + level * 3
  off, w, h = info_ref[row], info_ref[row + 1], info_ref[row + 2]
  wf, hf = w.astype(f32), h.astype(f32)
  s_tex = rec['s'] - jnp.floor(rec['s'])
  t_tex = rec['t'] - jnp.floor(rec['t'])
  if r.texture_filter == 'nearest':
    cc = jnp.clip((s_tex * wf).astype(jnp.int32), 0, w - 1)
    rr = jnp.clip((t_tex * hf).astype(jnp.int32), 0, h - 1)
    return texi, texels_ref[(off + rr * w + cc) * 4]
  x = s_tex * wf - 0.5
  y = t_tex * hf - 0.5
  x0, y0 = jnp.floor(x), jnp.floor(y)
  c0, r0 = x0.astype(jnp.int32), y0.astype(jnp.int32)
  c0 = jnp.where(c0 < 0, c0 + w, c0)
  r0 = jnp.where(r0 < 0, r0 + h, r0)
  wx = _rint((x - x0) * 256).astype(jnp.int32).astype(jnp.uint32)
  wy = _rint((y - y0) * 256).astype(jnp.int32).astype(jnp.uint32)
  i4 = (off + r0 * w + c0) * 4
  topv = lerp_packed(texels_ref[i4], texels_ref[i4 + 1], wx)
  botv = lerp_packed(texels_ref[i4 + 2], texels_ref[i4 + 3], wx)
  return texi, lerp_packed(topv, botv, wy)


def _lit(r, e, n, emis):
  """Per channel, the light of each pixel (`shade.shade`'s Lambert sum, directional
  lights and the headlight)."""
  nx, ny, nz = n
  light = [emis + r.global_ambient] * 3
  if r.headlight is not None:
    amb, dif = r.headlight
    ndl = jnp.maximum(-(nx * e(3) + ny * e(4) + nz * e(5)), 0.0)
    light = [light[i] + amb[i] + dif[i] * ndl for i in range(3)]
  for li, light_cfg in enumerate(r.lights):
    amb, dif = light_cfg.ambient, light_cfg.diffuse
    lx, ly, lz = (e(ENV_BASE + 3 * li + i) for i in range(3))
    ndl = jnp.maximum(-(nx * lx + ny * ly + nz * lz), 0.0)
    light = [light[i] + amb[i] + dif[i] * ndl for i in range(3)]
  return light


def _kernel(col_ref, env_ref, pix_ref, texels_ref, info_ref, nlev_ref, out_ref, *, r,
            n_planes, n_levels, channels_out):
  """One block of rows x W pixels of one frame (see `shade` for the inputs)."""
  c = lambda name: col_ref[COL[name]][None, :]                # (1, W)
  e = lambda i: env_ref[i]                                     # scalar
  k, ik, scale, sq = pix_ref[0], pix_ref[1], pix_ref[2], pix_ref[3]   # (ROWS, W)
  t, d, rec = _wall(c, e, k, ik, scale, sq)
  t, rec = _nearer_plane(e, r, n_planes, d, t, rec)

  # Shading (shade.shade).
  (dx, dy, dz), (nx, ny, nz) = d, (rec['nx'], rec['ny'], rec['nz'])
  hit = jnp.isfinite(t)
  tt = jnp.where(hit, t, 0.0)
  flip = (nx * dx + ny * dy + nz * dz) > 0
  n = (jnp.where(flip, -nx, nx), jnp.where(flip, -ny, ny), jnp.where(flip, -nz, nz))
  base = [rec['r'], rec['g'], rec['b']]
  if r.has_textures:
    texi, texel = _texel(r, texels_ref, info_ref, nlev_ref, n_levels, rec, n, d, tt)
    ch = lambda sh: (((texel >> sh) & jnp.uint32(255)).astype(jnp.int32).astype(jnp.float32) *
                     (1.0 / 255.0))
    has = texi >= 0
    base = [jnp.where(has, b_i * ch(sh), b_i) for b_i, sh in zip(base, (16, 8, 0))]
  light = _lit(r, e, n, rec['emis'])
  out = jnp.zeros(k.shape, jnp.uint32)
  for i, (b_i, sh) in enumerate(zip(base, (0, 8, 16))):
    colour = jnp.clip(b_i * light[i], 0.0, 1.0)
    bg = r.background[i]
    if r.fog is not None:
      f0, f1 = r.fog
      a = jnp.clip((tt - f0) / (f1 - f0), 0.0, 1.0)
      colour = colour * (1 - a) + bg * a
    colour = jnp.where(hit, colour, bg)
    v = _rint(colour * 255.0).astype(jnp.int32)
    if channels_out:
      out_ref[:, :, i] = v.astype(jnp.uint8)
    else:
      out = out | (v.astype(jnp.uint32) << sh)
  if not channels_out:
    out_ref[...] = out


def pixel_tables(r, rows: int = ROWS) -> jax.Array:
  """Per-pixel constants (4, H', W) float32 of the levelled camera: the slope k, 1/k,
  1/sqrt(1 + k^2) and sqrt(1 + k^2); H' = H rounded up to a multiple of `rows`."""
  xs, ys = camera.pixel_tans(r)
  norm = np.sqrt(1 + xs.astype(np.float64) ** 2).astype(np.float32)
  k = (ys[:, None] / norm[None, :]).astype(np.float32)
  hp = -(-r.height // rows) * rows
  k = np.concatenate([k, np.repeat(k[-1:], hp - r.height, 0)], 0)
  kk = jnp.asarray(k)
  # The same float32 ops as the XLA path (constant-folded there).
  return jnp.stack([kk, 1.0 / ops.safe(kk), 1.0 / jnp.sqrt(1 + kk * kk), jnp.sqrt(1 + kk * kk)])


def shade(r, col, env, interpret: bool | None = None, rows: int = ROWS,
          num_warps: int = 4, channels_out: bool = False):
  """RGB (H, W, 3) uint8 of one frame from its column record col (len(COL), W) and
  scalars env (see ENV_BASE, PLANE), float32. vmap it for a batch.

  interpret: None (default) compiles the kernel with Triton where the computation is
    lowered for CUDA and interprets it on other platforms (chosen when lowering, so a
    function traced on a CPU host still gets the kernel on a GPU); True / False force.
  rows: image rows per kernel program (rows x W must be a power of 2).
  num_warps: Triton warps per program.
  channels_out: the kernel stores the three uint8 channels itself (three strided byte
    stores per pixel) instead of one packed uint32 that XLA then unpacks.
  """
  n_planes = len(r.other_vis)
  pix = pixel_tables(r, rows)
  hp, w = pix.shape[1], r.width
  n_levels = int(r.scene.textures.info.shape[1])
  kernel = lambda *refs: _kernel(*refs, r=r, n_planes=n_planes, n_levels=n_levels,
                                 channels_out=channels_out)
  if channels_out:
    out_shape, out_block = (hp, w, 3), (rows, w, 3)
    out_dtype = jnp.uint8
  else:
    out_shape, out_block = (hp, w), (rows, w)
    out_dtype = jnp.uint32
  full = lambda a: pl.BlockSpec(a.shape, lambda i: (0,) * a.ndim)
  tex = r.scene.textures
  texels = tex.texels.reshape(-1)
  info = tex.info.reshape(-1)

  def call(interpret_, col, env):
    return pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct(out_shape, out_dtype),
        grid=(hp // rows,),
        in_specs=[full(col), full(env), pl.BlockSpec((4, rows, w), lambda i: (0, i, 0)),
                  full(texels), full(info), full(tex.nlev)],
        out_specs=pl.BlockSpec(out_block, lambda i: (i,) + (0,) * (len(out_block) - 1)),
        interpret=interpret_,
        # Triton, not Mosaic GPU (the default of some jax versions, which cannot vmap it).
        compiler_params=pltriton.CompilerParams(num_warps=num_warps),
    )(col, env, pix, texels, info, tex.nlev)

  if interpret is None:
    packed = jax.lax.platform_dependent(col, env, cuda=lambda c, e: call(False, c, e),
                                        default=lambda c, e: call(True, c, e))
  else:
    packed = call(interpret, col, env)
  if channels_out:
    return packed[:r.height]
  rgba = jax.lax.bitcast_convert_type(packed[:r.height], jnp.uint8)   # little-endian
  return rgba[..., :3]


def fused_inputs(r, data):
  """The kernel's inputs for one frame, from the same column cast as the XLA path
  (`camera.column_cast`): depth t (P,) float32, the column record (len(COL), W) and
  the frame scalars (ENV_BASE + 3 per light + len(PLANE) per plane,) float32."""
  o, cam_mat, xpos, xmat = camera.kinematics(r, data)
  table = frame_table(r.scene.geoms, data)
  hdir, _, dirs, fwd, _, (L,), t = camera.column_cast(r, o, cam_mat, xpos, xmat)
  others = r.other_vis
  if others:
    td, _, _ = cast.nearest_hit(r.scene, o, dirs, xpos, xmat, others)
    t = jnp.where(td < t, td, t)
  row = Rows(table[jnp.asarray(np.array(r.col_vis, np.int32))[L.j]])     # (W, ROW)
  mode = row.texmode
  nside = columns.side_normal(L)                                         # (W, 3)
  rgb, size = row.rgb, row.size
  fields = dict(
      ok=L.ok, ri=L.ri, ro=L.ro, zlo=L.zlo, zhi=L.zhi, olx=L.olx, oly=L.oly, hlx=L.hlx,
      hly=L.hly, cz=L.cz, xface=L.xface, nsx=nside[:, 0], nsy=nside[:, 1], nsz=nside[:, 2],
      hx=hdir[:, 0], hy=hdir[:, 1], r=rgb[:, 0], g=rgb[:, 1], b=rgb[:, 2],
      emis=row.emission, tex=jnp.where(mode == TEX_NONE, -1.0, row.texture),
      sx=size[:, 0], sy=size[:, 1], sz=size[:, 2], rep0=row.texrepeat0,
      rep1=row.texrepeat1, uni=row.texuniform)
  col = jnp.stack([jnp.broadcast_to(jnp.asarray(fields[n], jnp.float32), (r.width,))
                   for n in COL])
  env = [o, fwd]
  for light in r.lights:
    bmat = data.xmat[light.body].reshape(3, 3).astype(jnp.float32)
    env.append(ops.normalize(ops.to_world(bmat, jnp.asarray(light.dir, jnp.float32))))
  for i in others:
    env.append(_plane_scalars(Rows(table[i])))
  return t, col, jnp.concatenate(env)


def _plane_scalars(pr: Rows):
  """(len(PLANE),) float32 of one plane's frame-table row."""
  mode = pr.texmode
  rgb, size = pr.rgb, pr.size
  a0, b0, a1, b1 = pr.planar
  plane = dict(r=rgb[0], g=rgb[1], b=rgb[2], emis=pr.emission,
               tex=jnp.where(mode == TEX_NONE, -1.0, pr.texture), a0=a0, b0=b0, a1=a1,
               b1=b1, size0=size[0], size1=size[1])
  pos, mat = pr.pos, pr.mat_flat                                 # mat row-major
  plane.update(px=pos[0], py=pos[1], pz=pos[2],
               **{f'm{a}{b}': mat[3 * a + b] for a in range(3) for b in range(3)})
  return jnp.stack([jnp.asarray(plane[n], jnp.float32) for n in PLANE])


def render(r, data):
  """`Renderer.render` (no segmentation) shaded by the kernel: rgb (H, W, 3) uint8 and
  depth (H, W) float32."""
  t, col, env = fused_inputs(r, data)
  return shade(r, col, env), t.reshape(r.height, r.width)
