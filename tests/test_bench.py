"""`mjxnav bench`'s learner rows: each variant is the first learner's settings with its
own overrides on top of --set, and nothing else changes."""

import dataclasses

from mjxnav.app import bench, presets


def test_variants_are_the_first_learner_with_their_overrides():
  configs = bench.learner_configs(
      ['pqn', 'dqn'], ['epochs=1'],
      [['small', 'conv_features=16,32', 'conv_kernels=8,4', 'conv_strides=4,2', 'hidden=256'],
       ['bf16', 'compute_dtype=bfloat16']])
  assert list(configs) == ['pqn', 'dqn', 'pqn+small', 'pqn+bf16']
  pqn = dataclasses.replace(presets.LOW_LEVEL['pqn'], epochs=1)
  assert configs['pqn'] == pqn
  assert configs['dqn'] == dataclasses.replace(presets.LOW_LEVEL['dqn'], epochs=1)
  assert configs['pqn+small'] == dataclasses.replace(
      pqn, conv_features=(16, 32), conv_kernels=(8, 4), conv_strides=(4, 2), hidden=256)
  assert configs['pqn+bf16'] == dataclasses.replace(pqn, compute_dtype='bfloat16')
