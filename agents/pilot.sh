#!/usr/bin/env bash
# The v2 pilots of agents/README.md, by name: `agents/pilot.sh v2b` (the second: three runs one
# after another, one core), `agents/pilot.sh v2c` or `v2d` (the third, the fourth: two runs at
# once, a core each), `agents/pilot.sh v2e` (the fifth: one run), `agents/pilot.sh v2f` (the sixth:
# two at once), `agents/pilot.sh v2g` (the seventh: one run), `agents/pilot.sh v2h` (the eighth:
# three seeds at once on the two cores), `agents/pilot.sh v2i` (the ninth: one run).
# Resumable: a run cut off continues from its last checkpoint when the script is run again.
set -euo pipefail
cd "$(dirname "$0")/.."
run() {
  seeded 1 "$@"
}
seeded() {
  local seed=$1 out=$2; shift 2
  if [ -f "$out/train.json" ]; then echo "$out: done"; return; fi
  local resume=()
  if python -c "import sys; sys.path.insert(0, 'agents'); from pathlib import Path; from train_residual import latest_checkpoint; sys.exit(latest_checkpoint(Path('$out/checkpoints')) is None)"; then
    resume=(--resume)
  fi
  zoe train --seed "$seed" --out "$out" --vec-env dummy --threads 1 --no-progress-bar "${resume[@]}" "$@"
}
case "${1:-}" in
  v2b)
    run runs/v2b_ff_gamma_s1 --set gamma=0.999
    run runs/v2b_ff_scale_s1 --set residual.scale=0.1
    run runs/v2b_ff_both_s1 --set gamma=0.999 --set residual.scale=0.1
    ;;
  v2c)
    run runs/v2c_ff_asym_s1 --conf sac_asymmetric &
    first=$!
    run runs/v2c_ff_truth_s1 --conf sac_asymmetric --set residual.history_frames=0 &
    second=$!
    wait "$first"
    wait "$second"
    ;;
  v2d)
    run runs/v2d_ff_suite_s1 --env ZoeSuite-v1 &
    first=$!
    run runs/v2d_ff_suite_asym_s1 --conf sac_asymmetric --env ZoeSuite-v1 &
    second=$!
    wait "$first"
    wait "$second"
    ;;
  v2e)
    run runs/v2e_ff_delay_s1 --set actor_delay=10000
    ;;
  v2f)
    run runs/v2f_ff_suite_asym_slow_s1 --conf sac_asymmetric --env ZoeSuite-v1 --set actor_lr_scale=0.1 &
    first=$!
    run runs/v2f_ff_suite_asym_wide_s1 --conf sac_asymmetric --env ZoeSuite-v1 --set actor_delay=10000 \
      --set "policy_kwargs=dict(net_arch=[128, 128], log_std_init=-1)" &
    second=$!
    wait "$first"
    wait "$second"
    ;;
  v2g)
    run runs/v2g_ff_suite_asym_board_s1 --conf sac_asymmetric --env ZoeSuite-v1 --set residual.reward=board
    ;;
  v2h)
    pids=()
    for seed in 1 2 3; do
      seeded "$seed" "runs/v2h_ff_suite_asym_board_cost_s$seed" --conf sac_asymmetric --env ZoeSuite-v1 \
        --set residual.reward=board --set residual.correction_cost=1.0 &
      pids+=($!)
    done
    status=0
    for pid in "${pids[@]}"; do wait "$pid" || status=1; done  # every seed's run ends before the exit
    exit "$status"
    ;;
  v2i)
    run runs/v2i_ff_suite_asym_board_cost_ramp_s1 --conf sac_asymmetric --env ZoeSuite-v1 \
      --set residual.reward=board --set residual.correction_cost=1.0 --set authority_ramp=30000
    ;;
  *)
    echo "usage: agents/pilot.sh v2b|v2c|v2d|v2e|v2f|v2g|v2h|v2i" >&2
    exit 2
    ;;
esac
