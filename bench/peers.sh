#!/usr/bin/env bash
# kincal against scipy's Levenberg-Marquardt on the same machine, in one run.
#
#   bench/peers.sh [N] [REPEATS]        (defaults: N = 8000 readings, 5 scipy runs)
#
# Runs ../shared/peers/peer_bench.py --mode dist --methods scipy-lm-id REPEATS times (seeds
# 1..REPEATS) and `kincal benchmark --readings N --repeat 21 --json`, then prints the medians and
# the ratio. Both solve N ball-bar distances with 0.02 mm noise from a perturbed PUMA 560 (see
# docs/performance.md for how the two problems differ).
#
# Python: $PEERS_PYTHON if set, else the venv .venv-peers at the repo root (created on first
# use, `pip install numpy scipy`; set PEERS_PYBOTICS=1 to add pybotics). The shared folder is
# ../shared beside the repo (as CI lays it out), else $KINCAL_SHARED, else /work/shared.
set -euo pipefail

N=${1:-8000}
REPEATS=${2:-5}
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

SHARED=""
for dir in "$ROOT/../shared" "${KINCAL_SHARED:-}" /work/shared; do
    if [[ -n "$dir" && -f "$dir/peers/peer_bench.py" ]]; then
        SHARED=$(cd "$dir" && pwd)
        break
    fi
done
if [[ -z "$SHARED" ]]; then
    echo "peers.sh: cannot find shared/peers/peer_bench.py (looked in $ROOT/../shared," \
        "\$KINCAL_SHARED and /work/shared)" >&2
    exit 1
fi

PY=${PEERS_PYTHON:-}
if [[ -z "$PY" ]]; then
    VENV="$ROOT/.venv-peers"
    if [[ ! -x "$VENV/bin/python" ]]; then
        echo "peers.sh: creating $VENV (numpy, scipy)" >&2
        python3 -m venv "$VENV"
        "$VENV/bin/pip" install --quiet numpy scipy
        if [[ "${PEERS_PYBOTICS:-0}" == 1 ]]; then
            "$VENV/bin/pip" install --quiet pybotics || echo "peers.sh: pybotics failed; skipped" >&2
        fi
    fi
    PY="$VENV/bin/python"
fi

echo "peers.sh: building kincal (release)" >&2
(cd "$ROOT" && cargo build --release --quiet -p kincal-cli)
KINCAL="${CARGO_TARGET_DIR:-$ROOT/target}/release/kincal"

OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
LOAD_BEFORE=$(uptime)

for seed in $(seq 1 "$REPEATS"); do
    echo "peers.sh: scipy-lm-id, N = $N, seed $seed" >&2
    "$PY" "$SHARED/peers/peer_bench.py" --n "$N" --mode dist --methods scipy-lm-id \
        --seed "$seed" >"$OUT/scipy-$seed.txt"
done
echo "peers.sh: kincal benchmark, N = $N, 21 calibrations" >&2
"$KINCAL" benchmark --readings "$N" --repeat 21 --json >"$OUT/kincal.json"
LOAD_AFTER=$(uptime)

"$PY" - "$OUT" "$REPEATS" "$LOAD_BEFORE" "$LOAD_AFTER" <<'EOF'
import json, os, statistics, sys

out, repeats, load_before, load_after = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
runs = []
for seed in range(1, repeats + 1):
    lines = open(os.path.join(out, f"scipy-{seed}.txt")).read().splitlines()
    header = next(l.split() for l in lines if l.startswith("method "))
    row = next(l.split() for l in lines if l.startswith("scipy-lm-id "))
    rec = dict(zip(header, row))
    runs.append({k: float(rec[k]) for k in ("time_s", "val_rms", "val_drms")} | {"iters": rec["iters"]})
k = json.load(open(os.path.join(out, "kincal.json")))
med = lambda key: statistics.median(r[key] for r in runs)
scipy_t = med("time_s")
print(f"N = {k['readings']} ball-bar readings, 0.02 mm noise; load before: {load_before.strip()}")
print(f"{'method':34} {'median s':>10} {'min s':>9} {'max s':>9} {'iters':>6} "
      f"{'held-out pos RMS mm (aligned)':>30} {'held-out dist RMS mm':>21}")
print(f"{'scipy LM, identifiable subset':34} {scipy_t:10.4f} "
      f"{min(r['time_s'] for r in runs):9.4f} {max(r['time_s'] for r in runs):9.4f} "
      f"{runs[0]['iters']:>6} {med('val_rms'):30.4f} {med('val_drms'):21.4f}")
print(f"{'kincal, all 54 free (' + str(k['threads_used']) + ' threads)':34} {k['median_s']:10.4f} "
      f"{k['min_s']:9.4f} {k['max_s']:9.4f} {k['iterations']:>6} "
      f"{k['held_out_position_rms_aligned_mm']:30.4f} {k['held_out_distance_rms_mm']:21.4f}")
print(f"scipy runs: {repeats} (seeds 1..{repeats}); kincal runs: {k['repeat']} (seed {k['seed']})")
print(f"ratio (scipy median / kincal median): {scipy_t / k['median_s']:.0f}x")
print(f"load after: {load_after.strip()}")
print("position RMS after a best rigid alignment for both, as peer_bench.py reports it; kincal's")
print(f"unaligned figure (its chucks fix the world frame) is {k['held_out_position_rms_mm']:.4f} mm.")
EOF
