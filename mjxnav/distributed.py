"""Several devices and several hosts: the device mesh, `jax.distributed`, host agreement.

Training and evaluation run under `jax.shard_map` over a one-axis `Mesh` of every
device (`make_mesh`; axis `AXIS`): on one device that is a 1-device mesh, the same code.
The env batch and the replay buffer are split along their leading (env) axis, the
network parameters and optimizer state are replicated, gradients are summed across
the axis (`mjxnav.dqn`). See docs/SCALING.md.

Several hosts: call `initialize()` (the CLI's `mjxnav train --distributed`, or the
`JAX_COORDINATOR_ADDRESS`, `JAX_NUM_PROCESSES`, `JAX_PROCESS_ID` environment
variables) before anything touches a device. Every process then runs the same program
on its own devices; `jax.devices()` (and so `make_mesh()`) spans all of them.
The helpers below let the host loops of all processes agree (`any_process`,
`check_same`), which they must: every jitted step is a collective over all devices.
"""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjxnav.errors import ConfigError

__all__ = ['AXIS', 'make_mesh', 'replicated', 'initialize', 'requested_by_env',
           'is_primary', 'any_process', 'check_same', 'shard_count']

AXIS = 'dev'
"""The name of the mesh axis that envs, replay and evaluation episodes are split over."""

_ENV_VARS = ('JAX_COORDINATOR_ADDRESS', 'JAX_NUM_PROCESSES', 'JAX_PROCESS_ID')


def make_mesh(num_devices: int | None = None) -> Mesh:
  """A one-axis mesh (`AXIS`) over the first `num_devices` devices (default: all,
  of every process)."""
  devices = jax.devices()
  if num_devices is not None:
    if not 1 <= num_devices <= len(devices):
      raise ConfigError(f'num_devices must be in [1, {len(devices)}] (the devices '
                        f'present), got {num_devices}')
    if jax.process_count() > 1 and num_devices != len(devices):
      raise ConfigError('with several processes the mesh spans every device; limit the '
                        'devices per process with CUDA_VISIBLE_DEVICES instead')
    devices = devices[:num_devices]
  return Mesh(np.array(devices), (AXIS,))


def replicated(mesh: Mesh | None = None) -> NamedSharding:
  """The sharding that puts a full copy on every device of `mesh`."""
  return NamedSharding(mesh if mesh is not None else make_mesh(), PartitionSpec())


def shard_count(mesh: Mesh) -> int:
  return int(mesh.shape[AXIS])


def shard_map(f, mesh: Mesh, in_specs, out_specs):
  """`jax.shard_map` of `f` over `mesh`, without the varying-manual-axes type check.

  The check (`check_vma`) rejects a `lax.scan`/`while_loop` whose carry starts as a
  device-invariant constant and becomes device-varying, which env code written for
  `vmap` does all the time (brax wrappers, MJX solver loops, resets that fill zeros).
  Without it, values are per-device as in `pmap`: `psum` sums, gradients are local
  (mjxnav sums them explicitly) and a `PartitionSpec()` output is taken from device 0,
  so the code must keep such values equal on every device (the tests check that the
  params do).
  """
  return jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs,
                       check_vma=False)


# ------------------------------------------------------------------- jax.distributed

def requested_by_env() -> bool:
  """True when the environment asks for a multi-process run
  (JAX_COORDINATOR_ADDRESS set and JAX_NUM_PROCESSES > 1)."""
  try:
    n = int(os.environ.get('JAX_NUM_PROCESSES', '1'))
  except ValueError:
    n = 2  # let initialize() report the bad value
  return bool(os.environ.get('JAX_COORDINATOR_ADDRESS')) and n > 1


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> None:
  """`jax.distributed.initialize`, with the arguments or the JAX_* environment variables.

  With none of the three given anywhere, JAX detects the cluster itself (SLURM,
  Open MPI, Kubernetes, Cloud TPU). Does nothing if already initialized.

  Raises:
    ConfigError: a variable is malformed, only some are given, or devices were used
      before this call (it must come first).
  """
  if jax.distributed.is_initialized():
    return
  coordinator_address = coordinator_address or os.environ.get('JAX_COORDINATOR_ADDRESS')

  def int_var(value, name):
    if value is None and os.environ.get(name) is not None:
      try:
        value = int(os.environ[name])
      except ValueError:
        raise ConfigError(f'{name} must be an integer, got {os.environ[name]!r}') from None
    return value

  num_processes = int_var(num_processes, 'JAX_NUM_PROCESSES')
  process_id = int_var(process_id, 'JAX_PROCESS_ID')
  given = [v is not None for v in (coordinator_address, num_processes, process_id)]
  if any(given) and not all(given):
    missing = [n for n, g in zip(_ENV_VARS, given) if not g]
    raise ConfigError(f'a multi-process run needs {", ".join(_ENV_VARS)}; missing '
                      f'{", ".join(missing)} (same address and count on every process, '
                      'process ids 0..N-1)')
  if num_processes is not None and not 0 <= process_id < num_processes:
    raise ConfigError(f'JAX_PROCESS_ID must be in [0, {num_processes}), got {process_id}')
  try:
    jax.distributed.initialize(coordinator_address, num_processes, process_id)
  except RuntimeError as e:
    if 'before' in str(e):
      raise ConfigError('jax.distributed must be initialized before anything touches a '
                        f'device ({e}); call mjxnav.distributed.initialize() first') from None
    raise


def is_primary() -> bool:
  """Process 0: the one that writes logs."""
  return jax.process_index() == 0


# -------------------------------------------------------------- host-side agreement

def _allgather(x: np.ndarray) -> np.ndarray:
  return np.asarray(multihost_utils.process_allgather(np.asarray(x), tiled=False))


def any_process(flag: bool) -> bool:
  """`flag` or'ed over processes (a collective: every process must call it)."""
  if jax.process_count() == 1:
    return bool(flag)
  return bool(np.any(_allgather(np.array([bool(flag)], np.int32))))


def check_same(payload: dict[str, Any], what: str = 'configuration') -> None:
  """Raises ConfigError on every process unless all processes passed equal `payload`s
  (JSON-able). A collective: every process must call it.
  """
  if jax.process_count() == 1:
    return
  blob = json.dumps(payload, sort_keys=True, default=str).encode()
  digest = np.frombuffer(hashlib.sha256(blob).digest(), np.uint8)
  digests = _allgather(digest)
  if all(np.array_equal(d, digests[0]) for d in digests):
    return
  # Some differ: gather the payloads themselves to name the fields.
  sizes = _allgather(np.array([len(blob)], np.int32)).reshape(-1)
  padded = np.zeros(int(sizes.max()), np.uint8)
  padded[:len(blob)] = np.frombuffer(blob, np.uint8)
  blobs = _allgather(padded)
  docs = [json.loads(bytes(b[:s]).decode()) for b, s in zip(blobs, sizes)]
  lines = []
  for p, doc in enumerate(docs[1:], start=1):
    diff = sorted(_diff(docs[0], doc))
    if diff:
      lines.append(f'process {p}: ' + ', '.join(diff))
  raise ConfigError(f'the processes were started with different {what}s (against process '
                    f'0: {"; ".join(lines)}); start every process with the same command '
                    'line')


def _diff(a, b, prefix=''):
  if isinstance(a, dict) and isinstance(b, dict):
    for k in sorted(set(a) | set(b)):
      yield from _diff(a.get(k), b.get(k), f'{prefix}{k}.')
  elif a != b:
    yield f'{prefix[:-1] or "value"}={b!r} (not {a!r})'
