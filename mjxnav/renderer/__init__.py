"""A JAX raycast camera and LIDAR for MJX scenes (`Renderer`).

MJX's JAX backend has no camera and `mjx.ray` sees neither height fields nor cylinders,
so this package casts its own rays. A `Renderer` is built once from a `mujoco.MjModel`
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

Modules (the public API is this package's; the modules' functions are its parts):

  facade    `Renderer`: configuration, `build`, and the methods callers use
  scene     the scene tables (a pytree) built from an MjModel; the frame-table rows
  textures  2D textures at build: mip pyramids, the packed texel table; `brick_texture`
  cast      ray-primitive intersections per geom type, the dense nearest-hit cast
  columns   the columns method: walls at build, the per-column cast, wall records
  camera    pixel rays, one frame's cast and surface records, the XLA render
  surface   surface records at dense hits: normals per geom type, materials
  shade     materials, texture sampling, lighting, fog
  lidar     scan angles and ranges
  pallas    the columns method's shading as one fused GPU kernel
  ops       elementwise vector math that keeps XLA fusions
"""

from mjxnav.renderer.facade import METHODS, SHADINGS, TEXTURE_FILTERS, Renderer
from mjxnav.renderer.lidar import lidar_angles
from mjxnav.renderer.textures import brick_texture

__all__ = ['Renderer', 'brick_texture', 'lidar_angles', 'METHODS', 'SHADINGS',
           'TEXTURE_FILTERS']
