#!/usr/bin/env bash
# GNU parallel over a mirrorball batch: one process per shard. On one machine
# `mirrorball batch --jobs K` does the same in one process (and shares a
# memory budget); parallel is useful across machines that see the same
# folder (--sshlogin), or to keep each shard in its own process and log.
#
#   bash docs/batch/parallel.sh captures.jsonl maps 4
#   bash docs/batch/parallel.sh captures.jsonl maps 8 --sshlogin 4/node1,4/node2
#
# Re-running the same command redoes only what failed or changed.
set -euo pipefail

manifest=${1:?usage: parallel.sh MANIFEST OUT SHARDS [parallel options]}
out=${2:?usage: parallel.sh MANIFEST OUT SHARDS [parallel options]}
shards=${3:?usage: parallel.sh MANIFEST OUT SHARDS [parallel options]}
shift 3

# One thread per shard when the shards fill the cores; --halt never lets every
# shard finish even if another had failures; the job log lists each shard's
# exit status (0: all done or skipped, 1: some capture failed).
mkdir -p "$out"
parallel --jobs "$shards" --halt never --joblog "$out/parallel.log" "$@" \
  mirrorball batch "$manifest" --out "$out" --shard "{}/$shards" --threads 1 --quiet \
  ::: $(seq 0 $((shards - 1)))
