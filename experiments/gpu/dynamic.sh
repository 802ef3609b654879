#!/usr/bin/env bash
# Device call (carry: [".whl"]): the dynamic-obstacle task on one GPU -- train the LIDAR
# meta-policy over drive/yield (MIN minutes, default 4), eval-table over 1000 episodes
# per selector, the LIDAR episode video. Results under $OUT.
source experiments/gpu/session1.sh none
R=runs/dynamic
# A timeout below the call's own (RUN_S) leaves time to pack what exists; line-buffered
# filters keep the log complete up to a kill.
PYTHONUNBUFFERED=1 timeout ${RUN_S:-500} python3 experiments/dynamic_run.py --out $R --preset gpu \
  --minutes ${MIN:-4} 2>&1 | stdbuf -oL tr '\r' '\n' | grep --line-buffered -v '^ *$' \
  | grep --line-buffered -v '%|' | tee $OUT/log.txt | tail -40
cp $R/meta/metrics.jsonl $OUT/metrics_meta.jsonl 2>/dev/null
cp $R/table/table.md $R/table/results.json $R/table/activation_map.png $OUT/ 2>/dev/null
cp $R/table/episode.* $OUT/ 2>/dev/null
tar czf $OUT/dynamic.tgz -C runs --exclude='dynamic/meta/tb' dynamic
ls -la $OUT
