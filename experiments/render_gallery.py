"""Side-by-side PNGs: this renderer vs `mujoco.Renderer` (OpenGL) on a few scenes.

    MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa python -m experiments.render_gallery --out runs/gallery

Each PNG holds, left to right: mujoco.Renderer RGB, ours RGB, ours depth (grey, near =
bright), both at the same resolution; one row per resolution (64x48 upscaled, and a
larger one). Scenes: the benchmark corridor (brick walls, columns method), the same
with a dense cast, and a terrain height field with a tilted camera.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import jax
import numpy as np
from PIL import Image

from experiments.bench_render import make_scene
from mjxnav._mjx import mujoco, mjx
from mjxnav.renderer import Renderer


def terrain_model():
  rng = np.random.default_rng(3)
  n = 24
  yy, xx = np.mgrid[0:n, 0:n] / (n - 1)
  h = 0.5 + 0.25 * np.sin(6 * xx) * np.cos(5 * yy) + 0.1 * rng.uniform(size=(n, n))
  elev = ' '.join(f'{v:.3f}' for v in h.ravel())
  xml = f'''<mujoco><default><geom contype="0" conaffinity="0"/></default>
    <asset><texture name="g" type="2d" builtin="checker" rgb1=".45 .6 .35" rgb2=".35 .5 .3"
              width="64" height="64"/>
      <material name="g" texture="g" texrepeat="8 8"/>
      <hfield name="hf" nrow="{n}" ncol="{n}" size="3 3 .4 .1" elevation="{elev}"/></asset>
    <worldbody><light directional="true" dir=".4 .3 -1" diffuse=".6 .6 .6" castshadow="false"/>
      <geom type="hfield" hfield="hf" material="g"/>
      <geom type="box" size=".15 .15 .15" pos=".5 .3 .5" rgba=".8 .3 .2 1"/>
      <geom type="sphere" size=".15" pos="1 -.4 .5" rgba=".2 .4 .8 1"/>
      <geom type="cylinder" size=".1 .2" pos="1.4 .6 .5" rgba=".8 .8 .2 1"/>
      <camera name="front" pos="-1.5 0 .9" xyaxes="0 -1 0 .35 0 .94" fovy="60"/>
    </worldbody></mujoco>'''
  return mujoco.MjModel.from_xml_string(xml)


def panel(m, d, camera, w, h, method, exclude=()):
  r = Renderer.build(m, camera, w, h, method=method, exclude_bodies=exclude)
  dx = mjx.put_data(m, d)
  rgb, depth = jax.jit(r.render)(dx)
  g = mujoco.Renderer(m, h, w)
  opt = mujoco.MjvOption()
  g.update_scene(d, camera, scene_option=opt)
  ref = g.render()
  g.close()
  depth = np.asarray(depth)
  fin = np.isfinite(depth)
  grey = np.zeros_like(depth)
  if fin.any():
    grey[fin] = 1 - depth[fin] / depth[fin].max()
  dep = np.repeat((grey * 255).astype(np.uint8)[..., None], 3, -1)
  return np.concatenate([ref, np.asarray(rgb), dep], 1), r


def upscale(img, f):
  return np.repeat(np.repeat(img, f, 0), f, 1)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--out', default='runs/gallery')
  a = p.parse_args(argv)
  os.makedirs(a.out, exist_ok=True)

  m, cam, segs = make_scene('corridor')
  d = mujoco.MjData(m)
  # Stand a quarter along the longest straight, looking along it.
  k = int(np.argmax(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)))
  (x0, y0), (x1, y1) = segs[k]
  yaw = math.atan2(y1 - y0, x1 - x0)
  d.mocap_pos[0] = [0.75 * x0 + 0.25 * x1, 0.75 * y0 + 0.25 * y1, 0]
  d.mocap_quat[0] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
  mujoco.mj_forward(m, d)
  for method in ('columns', 'dense'):
    rows = []
    small, r = panel(m, d, cam, 64, 48, method, ('robot',))
    rows.append(upscale(small, 4))
    big, _ = panel(m, d, cam, 256, 192, method, ('robot',))
    rows.append(big)
    Image.fromarray(np.concatenate(rows, 0)).save(f'{a.out}/corridor_{method}.png')
    print(f'corridor_{method}.png:', r.describe())
  m = terrain_model()
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  small, r = panel(m, d, 'front', 64, 48, 'auto')
  big, _ = panel(m, d, 'front', 256, 192, 'auto')
  Image.fromarray(np.concatenate([upscale(small, 4), big], 0)).save(f'{a.out}/terrain.png')
  print('terrain.png:', r.describe())


if __name__ == '__main__':
  main(sys.argv[1:])
