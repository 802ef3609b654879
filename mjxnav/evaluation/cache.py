"""Evaluations read back instead of run again: every episode's outcome on disk, keyed
by everything it depends on (the policies' checkpoints, env options, N, episodes,
seed, devices)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Sequence

import jax
import numpy as np

from mjxnav.evaluation.build import resolve_run_dir
from mjxnav.evaluation.result import EvalResult


def fingerprint(spec: str | None):
  """What identifies a policy for `results_key`: its name, or a digest of a run
  directory's checkpoints and settings files, or of every file of a checkpoint
  directory given itself (a retrained run differs; the same run copied or cloned
  elsewhere does not)."""
  if spec is None:
    return None
  path = Path(resolve_run_dir(spec))
  if not path.is_dir():
    return spec
  if (path / 'checkpoints').is_dir():  # a run directory
    files = [*path.glob('*.json'), *(path / 'checkpoints').rglob('*')]
  else:  # its checkpoints/, checkpoints/best or checkpoints/last (`dqn.load_policy`)
    files = list(path.rglob('*'))
  files = sorted(f for f in files if f.is_file())
  digest = hashlib.sha256()
  for f in files:
    digest.update(str(f.relative_to(path)).encode() + b'\0')
    with open(f, 'rb') as fh:  # streamed: a last checkpoint holds ~27 MB
      digest.update(hashlib.file_digest(fh, 'sha256').digest())
  return digest.hexdigest()


def fingerprints(low: Sequence[str], meta_dir: str | None, single: str | None) -> dict:
  """`fingerprint` of every policy of an evaluation, for `results_key`."""
  return {'low': [fingerprint(s) for s in low], 'meta': fingerprint(meta_dir),
          'single': fingerprint(single)}


def results_key(env_name, fingerprints, env_kwargs, n_steps, episodes, seed,
                policies, **settings) -> str:
  """Everything an evaluation's results depend on, as a string to compare
  (`fingerprints`: `fingerprints`'s; `settings`: any other evaluator options, e.g.
  max_meta_steps)."""
  return json.dumps({'env': env_name, **fingerprints,
                     'env_kwargs': env_kwargs, 'n_steps': n_steps, 'episodes': episodes,
                     'seed': seed, 'policies': list(policies) if policies else None,
                     'devices': jax.device_count(), **settings}, sort_keys=True, default=str)


EPISODE_FIELDS = ('returns', 'success', 'length', 'collision', 'end_xy', 'end_progress',
                  'end_active')


def write_episodes(results, path, fields: Sequence[str] = EPISODE_FIELDS, **extra) -> Path:
  """Every episode's outcome, for analyses the table does not make (e.g. paired
  comparisons: episode i starts from the same key under every policy, and a row's
  episodes do not depend on the other rows evaluated with it). `policies` (S,) names
  the rows; each of `fields` is (S, E, ...) as in `EvalResult`; `extra` arrays
  are stored beside them."""
  np.savez_compressed(path, policies=np.array(list(results)), **extra,
                      **{f: np.stack([getattr(r, f) for r in results.values()])
                         for f in fields})
  return Path(path)


RESULT_FIELDS = tuple(f.name for f in dataclasses.fields(EvalResult) if f.name != 'name')


def save_results(path: Path, key: str, results: dict) -> None:
  """An evaluation's results (every `EvalResult` field, as `write_episodes`
  lays them out) with their `results_key`, so that a table or a layout sweep run
  again (interrupted, or with more layouts) need not evaluate them again; written
  whole or not at all."""
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(path.stem + '.tmp.npz')
  os.replace(write_episodes(results, tmp, RESULT_FIELDS, key=np.array(key)), path)


def read_back_or_evaluate(what: str, cache: Path, key: str, evaluate) -> tuple[dict, bool]:
  """(`load_results(cache, key)`, True) if `cache` holds these results, else
  (`evaluate()`, False), saved to `cache` first."""
  results = load_results(cache, key)
  if results is not None:
    print(f'{what}: evaluated before with the same policies and settings ({cache}); not again')
    return results, True
  results = evaluate()
  save_results(cache, key, results)
  return results, False


def load_results(path: Path, key: str) -> dict | None:
  """`save_results`'s results if `path` holds them for `key`; None if absent, made
  with other policies or settings, or unreadable (then it is evaluated again)."""
  if not path.exists():
    return None
  try:
    with np.load(path, allow_pickle=False) as f:
      if 'key' not in f.files or str(f['key']) != key:  # no key: an older version's file
        return None
      return {str(name): EvalResult(str(name), **{k: f[k][i] for k in RESULT_FIELDS})
              for i, name in enumerate(f['policies'])}
  except Exception as e:  # noqa: BLE001 - a truncated or foreign file: evaluate again
    print(f'note: could not read {path} ({type(e).__name__}); evaluating again')
    return None
