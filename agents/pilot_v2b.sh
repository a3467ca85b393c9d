#!/usr/bin/env bash
# The second v2 pilot (agents/README.md): three feedforward runs, one core, one after another.
# Resumable: a run cut off continues from its last checkpoint when the script is run again.
set -euo pipefail
cd "$(dirname "$0")/.."
run() {
  local out=$1; shift
  if [ -f "$out/train.json" ]; then echo "$out: done"; return; fi
  local resume=()
  if python -c "import sys; sys.path.insert(0, 'agents'); from pathlib import Path; from train_residual import latest_checkpoint; sys.exit(latest_checkpoint(Path('$out/checkpoints')) is None)"; then
    resume=(--resume)
  fi
  zoe train --seed 1 --out "$out" --vec-env dummy --threads 1 --no-progress-bar "${resume[@]}" "$@"
}
run runs/v2b_ff_gamma_s1 --set gamma=0.999
run runs/v2b_ff_scale_s1 --set residual.scale=0.1
run runs/v2b_ff_both_s1 --set gamma=0.999 --set residual.scale=0.1
