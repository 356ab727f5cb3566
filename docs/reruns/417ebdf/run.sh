#!/bin/bash
# Re-runs the issue-13 campaigns of docs/results.md at commit 417ebdf (docs/reruns/417ebdf).
set -x
D=${DECKLAND:-deckland}  # the release binary built at commit 417ebdf
cd "$(git rev-parse --show-toplevel)"
O=out/417ebdf
t() { local s=$(date +%s); "$@"; echo "ELAPSED $(( $(date +%s)-s )) s: $*" >> $O/times.txt; }
t $D campaign --scenario paper-stationary --runs 64 --runner lockstep --series --out $O/stationary-64
t $D campaign --scenario paper-moving --runs 8 --runner lockstep --series --out $O/moving-8
t $D campaign --scenario paper-moving --runs 1000 --runner lockstep --series --out $O/moving-1000
t $D campaign --scenario docs/campaigns/wind2.toml --runs 1000 --runner lockstep --out $O/wind2-1000
t $D campaign --scenario paper-moving --runner lockstep --sweep --inner-loops attitude-lag --tau-attitudes 0.04,0.08,0.25 --runs 200 --out $O/sweep-attitude-lag
t $D campaign --scenario paper-moving --runner lockstep --sweep --delays 0.01,0.02 --runs 200 --out $O/sweep-delay
t $D campaign --scenario paper-moving --runner lockstep --sweep --inner-loops rate-loop,attitude-lag --tau-attitudes 0.04 --vibrations 0.02 --runs 200 --out $O/sweep-vibration
t $D campaign --scenario paper-moving --runner lockstep --sweep --inner-loops attitude-lag --tau-attitudes 0.25 --delays 0.02 --runs 200 --out $O/sweep-slowest
t $D campaign --scenario docs/campaigns/thrust-0.8.toml --runs 200 --runner lockstep --out $O/thrust-0.8
t $D campaign --scenario docs/campaigns/thrust-1.2.toml --runs 200 --runner lockstep --out $O/thrust-1.2
t $D campaign --scenario docs/campaigns/clutter.toml --runs 1000 --runner lockstep --out $O/clutter-1000
t $D campaign --scenario paper-moving --runs 1000 --faults random --runner actors --out $O/faults-1000
t $D campaign --scenario full-scale-ss4 --runner lockstep --sweep --amplitudes 0.05,0.2,0.5,1,1.5,2 --periods 1 --winds 0,5,10 --runs 200 --out $O/sweep-ss
t $D campaign --scenario full-scale-ss4 --runner lockstep --sweep --amplitudes 0.05,0.2 --periods 1 --winds 0,5,10 --runs 1000 --out $O/sweep-ss12-1000
echo ALLDONE >> $O/times.txt
