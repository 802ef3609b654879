"""2D textures at build time: the model's images, their mip pyramids, the texel table.

Also `brick_texture`, a generator of seamless brick images for wall materials.
Sampling (at render time) is `shade.sample_texture`.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from mjxnav._mjx import mujoco
from mjxnav.errors import ConfigError

# Columns of `Textures.info`.
OFFSET, WIDTH, HEIGHT = 0, 1, 2
# Columns of `Textures.texels`: each texel and its neighbours (GL_REPEAT-wrapped).
SELF, RIGHT, BELOW, BELOW_RIGHT = 0, 1, 2, 3


@flax.struct.dataclass
class Textures:
  """All mip levels of the 2D textures the visible geoms map, in one table.

  Texture k's level l is the texels info[k, l, OFFSET] onwards, row-major, of
  info[k, l, WIDTH] x info[k, l, HEIGHT]; rows past a texture's nlev[k] levels repeat
  its last. Packed so that a pixel's (offset, width, height) is one gather. Without
  any mapped texture the table holds one white texel.
  """
  texels: jax.Array   # uint32 (N, 4): RGB as 0x00RRGGBB; per texel itself and its
                      #   right, lower and lower-right neighbours (one gather per sample)
  info: jax.Array     # int32 (T, L, 3): offset, width, height of each texture's levels
  nlev: jax.Array     # int32 (T,): number of mip levels of each texture


def model_texture(m: mujoco.MjModel, t: int) -> np.ndarray:
  """Texture t of the model as float32 (h, w, 3) in [0, 1], row 0 first in tex_data."""
  w, h, c = int(m.tex_width[t]), int(m.tex_height[t]), int(m.tex_nchannel[t])
  a = int(m.tex_adr[t])
  data = np.asarray(m.tex_data[a:a + w * h * c], np.float32).reshape(h, w, c)
  if c == 1:
    data = np.repeat(data, 3, axis=2)
  return data[..., :3] / 255.0


def mip_pyramid(tex: np.ndarray) -> list[np.ndarray]:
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


def _quads(level: np.ndarray) -> np.ndarray:
  """(h*w, 4, 3): each texel with its right, lower and lower-right neighbours.

  Wrapped as GL_REPEAT: a bilinear sample is then one gather of 4 packed texels with
  one index per pixel, instead of 4 gathers whose 4 indices go through device memory.
  """
  quad = [level, np.roll(level, -1, axis=1), np.roll(level, -1, axis=0),
          np.roll(level, (-1, -1), axis=(0, 1))]
  return np.stack([q.reshape(-1, 3) for q in quad], axis=1)


def texture_table(m: mujoco.MjModel, tex_used: list[int]) -> Textures:
  """The `Textures` of model textures `tex_used` (their order gives their index)."""
  levels_all, info = [], []
  max_lev = 1
  offset = 0
  for t in tex_used:
    levs = mip_pyramid(model_texture(m, t))
    rows = []
    for lv in levs:
      rows.append((offset, lv.shape[1], lv.shape[0]))
      levels_all.append(_quads(lv))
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
  return Textures(texels=jnp.asarray(texels), info=jnp.asarray(tex_info),
                  nlev=jnp.asarray(tex_nlev))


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
