"""The planar LIDAR: scan angles and ranges from a site, cast densely (exact)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.errors import ConfigError, unknown
from mjxnav.renderer import cast, ops
from mjxnav.renderer.scene import Scene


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


def site_id(scene: Scene, site) -> int:
  """The id of a site given by name or id; raises for unknown ones."""
  if isinstance(site, (int, np.integer)):
    if not 0 <= int(site) < len(scene.site_names):
      raise ConfigError(f'lidar: site id {int(site)} out of range: the model has '
                        f'{len(scene.site_names)}')
    return int(site)
  if site not in scene.site_names:
    raise unknown('site', site, [n for n in scene.site_names if n])
  return scene.site_names.index(site)


def seen_geoms(scene: Scene, site) -> tuple[int, ...]:
  """Model geom ids a LIDAR at `site` sees: visible geoms off the site's robot."""
  s = site_id(scene, site)
  root = scene.body_rootid[scene.site_bodyid[s]]
  keep = [i for i, b in enumerate(scene.geoms.bodies)
          if root == 0 or scene.body_rootid[b] != root]
  return tuple(scene.geoms.model_ids[i] for i in keep)


def scan(scene: Scene, data, site, n_rays: int, max_range: float, fov: float,
         min_range: float) -> jax.Array:
  """Ranges float32 (n_rays,) from `site` in `data` (see `Renderer.lidar`)."""
  if not 0 <= min_range < max_range:
    raise ConfigError(f'lidar: need 0 <= min_range < max_range, got {min_range}, '
                      f'{max_range}')
  s = site_id(scene, site)
  ang = lidar_angles(n_rays, fov)
  local = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1).astype(np.float32)
  smat = data.site_xmat[s].reshape(3, 3).astype(jnp.float32)
  dirs = ops.to_world(smat[None], jnp.asarray(local))
  o = data.site_xpos[s].astype(jnp.float32)
  keep = set(seen_geoms(scene, site))
  subset = [i for i, g in enumerate(scene.geoms.model_ids) if g in keep]
  if not subset:
    return jnp.full((n_rays,), max_range, jnp.float32)
  t = cast.nearest_hit(scene, o, dirs, data.geom_xpos.astype(jnp.float32),
                       data.geom_xmat.astype(jnp.float32), subset)[0]
  return jnp.clip(jnp.where(jnp.isfinite(t), t, max_range), min_range,
                  max_range).astype(jnp.float32)
