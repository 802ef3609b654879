"""Wall-time bookkeeping of the experiment scripts' stages: OUT/timings.json, kept across
resumed runs (a stage run again replaces its entry)."""

from __future__ import annotations

import json
import os
import time


class StageTimings:
  """`stamp(name, t0, **extra)` records a stage that started at `time.perf_counter()`
  value `t0`; `finish()` adds the total of every stage's wall time."""

  def __init__(self, out_dir: str, device: str):
    self.path = os.path.join(out_dir, 'timings.json')
    self.data = json.load(open(self.path)) if os.path.exists(self.path) else {}
    self.data['device'] = device

  def _write(self):
    with open(self.path, 'w') as f:
      json.dump(self.data, f, indent=1)

  def stamp(self, name: str, t0: float, **extra):
    self.data[name] = {'wall_s': time.perf_counter() - t0, **extra}
    self._write()
    print(f'== {name}: {self.data[name]["wall_s"]:.0f} s', flush=True)

  def finish(self):
    total = sum(v['wall_s'] for v in self.data.values() if isinstance(v, dict) and 'wall_s' in v)
    self.data['total_wall_s'] = total
    self._write()
    print(f'total wall time of the stages: {total:.0f} s')
