#!/bin/bash
# rapid alternation of two sonofrag binaries on bench split; prints per-run phase ms/step
cd /work/main
for r in $(seq 1 $1); do for b in $2 $3; do
  /tmp/s12/sonofrag-$b bench split --threads 1 --warm-up 200 --steps 100 --out /tmp/s12/minab-$b >/dev/null 2>&1
  awk -F, -v b=$b -v r=$r 'NR>1 {printf "%s=%s ", $1, $2} END {print ""}' /tmp/s12/minab-$b/split.csv | sed "s/^/$r $b /"
done; done
