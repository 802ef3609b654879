"""Peak host memory (ru_maxrss) of a DQN resume with a saved replay on the CPU
(docs/PERFORMANCE.md):
probe-pixel-corridor (12x16x3 uint8), replay 400k frames (~230 MB a copy).

  python experiments/resume_memory.py fresh DIR    # a 160-step run into DIR
  python experiments/resume_memory.py resume DIR   # resumed to 320 steps
"""
import resource
import sys

from mjxnav import runner

ov = ['num_envs=16', 'iterations_per_chunk=10', 'replay_size=400000', 'burn_in=64',
      'batch_size=16', 'eval_every=100000', 'eval_episodes=16', 'checkpoint_every=160',
      'save_replay=true']
mode, out = sys.argv[1], sys.argv[2]
steps = 160 if mode == 'fresh' else 320
runner.train('probe-pixel-corridor', out_dir=out, resume=mode == 'resume',
             overrides=ov + [f'total_steps={steps}'], progress=False)
print(mode, 'maxrss MB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, flush=True)
