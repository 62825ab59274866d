#!/bin/bash
# For each golden session: `hapticalign daemon` and `hapticalign sim replay --compare` as separate processes.
cd "$(dirname "$0")/../.."
for n in clean moving untracked gross too_few clustered; do
  d=$(mktemp -d); port=$((17000 + RANDOM % 2000)); st=live$RANDOM
  .venv/bin/hapticalign sim replay tests/sessions/$n.mcap --station $st --listen tcp/127.0.0.1:$port --link $d/touch --wait-for-daemon 30 --compare > $d/replay.out 2>$d/replay.err &
  rp=$!
  sleep 3
  .venv/bin/hapticalign daemon --device $d/touch --station $st --connect tcp/127.0.0.1:$port --record-dir $d/rec --log-level WARNING --insecure 2>$d/daemon.err &
  dp=$!
  wait $rp; rc=$?
  kill -TERM $dp; wait $dp
  echo "$n rc=$rc $(grep compared $d/replay.out)"
done
