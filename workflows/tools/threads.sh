#!/bin/sh
# OpenMP threads for one stage of a make run, so that jobs × threads never exceeds the cores.
#   threads.sh auto   cores / make jobs (from MAKEFLAGS: -jN; plain -j counts as unlimited: 1 each)
#   threads.sh N      N, refused (exit 2, one line on stderr) when the jobs × N exceed the cores
# pipeline.mk calls it for THREADS=N from its recipes, where make exports MAKEFLAGS with the -j of the run
# (THREADS=auto, its default, shares the cores among the running stages instead: --share-cores).
want=${1:-auto}
cores=$(nproc 2>/dev/null || echo 1)
jobs=$(printf '%s\n' " $MAKEFLAGS" | sed -n 's/.* -j\([0-9]*\).*/\1/p' | head -n 1)
case "$MAKEFLAGS" in
  *" -j "*|*" -j") [ -z "$jobs" ] && jobs=$cores ;;
esac
[ -z "$jobs" ] && jobs=1
if [ "$want" = auto ]; then
  t=$((cores / jobs)); [ "$t" -lt 1 ] && t=1
  echo "$t"
  exit 0
fi
case "$want" in
  ''|*[!0-9]*) echo "threads.sh: THREADS must be a positive integer or auto, not '$want'" >&2; exit 2 ;;
esac
if [ "$want" -gt 1 ] && [ $((want * jobs)) -gt "$cores" ]; then
  echo "pipeline.mk: THREADS=$want with $jobs make jobs puts $((want * jobs)) threads on $cores cores; use THREADS=auto (or THREADS=$((cores / jobs > 0 ? cores / jobs : 1))) or fewer jobs" >&2
  exit 2
fi
echo "$want"
