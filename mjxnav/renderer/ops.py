"""Elementwise vector math for per-pixel code, written so that XLA keeps it fused.

Vectors are arrays whose last axis holds the components (size 2 or 3). Everything is
written out per component: a reduction, stack or matmul over a tiny axis would end an
XLA fusion and store its per-pixel operands (and a matmul would take the GPU's TF32
default).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# Divisor floor: keeps 1/x finite (and signed) for ray components that are exactly 0.
TINY = 1e-20


def safe(x):
  """x with |x| >= TINY, sign kept (so that 1/x and a/x stay finite)."""
  return jnp.where(jnp.abs(x) < TINY, jnp.where(x < 0, -TINY, TINY), x)


def to_local(mat, v):
  """mat^T v for rotation matrices mat (..., 3, 3) and vectors v (..., 3), elementwise.

  Elementwise (not einsum) so that the GPU's TF32 matmul default never touches geometry.
  """
  return (v[..., 0:1] * mat[..., 0, :] + v[..., 1:2] * mat[..., 1, :] +
          v[..., 2:3] * mat[..., 2, :])


def to_world(mat, v):
  """mat v, elementwise (see `to_local`)."""
  return (v[..., 0:1] * mat[..., :, 0] + v[..., 1:2] * mat[..., :, 1] +
          v[..., 2:3] * mat[..., :, 2])


def dot(a, b):
  """Dot product over the last axis (size 2 or 3), unrolled: a reduction over a tiny
  axis would end an XLA fusion and materialise its operands per pixel."""
  out = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
  return out + a[..., 2] * b[..., 2] if a.shape[-1] == 3 and b.shape[-1] == 3 else out


def norm(v):
  """Euclidean length over the last axis."""
  return jnp.sqrt(dot(v, v))


def normalize(v):
  """v / |v| over the last axis (zero vectors stay finite)."""
  return v / jnp.maximum(norm(v), 1e-30)[..., None]


def max3(x):
  """Maximum over a last axis of size 3."""
  return jnp.maximum(jnp.maximum(x[..., 0], x[..., 1]), x[..., 2])


def min3(x):
  """Minimum over a last axis of size 3."""
  return jnp.minimum(jnp.minimum(x[..., 0], x[..., 1]), x[..., 2])


def argmax3(x):
  """argmax over a last axis of size 3, elementwise (first index wins ties)."""
  a, b, c = x[..., 0], x[..., 1], x[..., 2]
  return jnp.where((a >= b) & (a >= c), 0, jnp.where(b >= c, 1, 2))


def vec3(x, y, z):
  """Vectors (..., 3) from components (broadcast against each other), built with
  selects on a lane index: a stack or concatenate of per-pixel arrays is a separate
  XLA kernel that stores its operands, a select fuses with its producers and users."""
  x, y, z = jnp.broadcast_arrays(x, y, z)
  lane = jax.lax.broadcasted_iota(jnp.int32, x.shape + (3,), x.ndim)
  return jnp.where(lane == 0, x[..., None], jnp.where(lane == 1, y[..., None], z[..., None]))


def unit3(ax, dtype=jnp.float32):
  """One-hot (..., 3) of axis indices, elementwise."""
  lane = jax.lax.broadcasted_iota(jnp.int32, jnp.shape(ax) + (3,), jnp.ndim(ax))
  return (lane == jnp.asarray(ax)[..., None]).astype(dtype)


def min_argmin(t, axis=1):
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


def first_root(b, disc, a=1.0):
  """Smallest root >= 0 of a t^2 + 2 b t + c = 0 given disc = b^2 - a c (inf if none).

  Returns (t, t0, t1) with the two roots (inf where there is no real root).
  """
  ok = disc >= 0
  sq = jnp.sqrt(jnp.where(ok, disc, 0.0))
  t0 = jnp.where(ok, (-b - sq) / a, jnp.inf)
  t1 = jnp.where(ok, (-b + sq) / a, jnp.inf)
  t = jnp.where(t0 >= 0, t0, jnp.where(t1 >= 0, t1, jnp.inf))
  return t, t0, t1


def select(mask, a: dict, b: dict) -> dict:
  """Fieldwise where(mask, a, b) of two record dicts (mask (P,), fields (P, ...))."""
  out = {}
  for key in a:
    m = mask.reshape(mask.shape + (1,) * (a[key].ndim - mask.ndim))
    out[key] = jnp.where(m, a[key], b[key])
  return out
