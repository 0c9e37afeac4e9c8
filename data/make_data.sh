#!/usr/bin/env bash
# Regenerate the bundled SYNTHETIC data set: data/params_true.json and data/logs/* (what comes back
# bit for bit and what does not: below).
# Run from anywhere with the project's Python environment active (or PYTHON=/path/to/python).
# Uses `sgcmg synthesize` when the installed `sgcmg` has that sub-command, otherwise the same code
# through `python -m sgcmg_cli synthesize` (identical arguments, identical bytes).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python}"
# The bundled logs were written by an earlier build (XLA's default CPU loop runtime, lax.cbrt in the
# bearing stiffness).  Today's build rounds differently, and an adaptive path moves at the tolerance
# level when the rounding does (~1e-3 encoder counts): the CSVs come back identical but for one
# sample of constant_rate_6000, a reading that sat at a half count (t = 0.957 s, 58933 against 58932
# counts; under SGCMG_FUSED_LOOP=0, t = 0.574 s instead), and the sidecars' step counts differ.  The
# logs are the main job's data and are kept as they are.

if command -v sgcmg >/dev/null 2>&1 && sgcmg synthesize --help >/dev/null 2>&1; then
    synth() { sgcmg synthesize "$@"; }
else
    synth() { "$PY" -m sgcmg_cli synthesize "$@"; }
fi

# The "unknown truth": the paper's defaults with the friction parameters and the preload moved.
"$PY" - <<'PYEOF'
import sgcmg_jax as sj

truth = {"friction.sigma0": 1.6e5, "friction.sigma1": 25.0, "friction.F_S": 15.0, "friction.F_C": 9.2,
         "friction.omega_s": 2.2, "bearing.preload": 6.0}
sj.save_params(sj.set_params(sj.paper_params(), truth), "data/params_true.json")
print("wrote data/params_true.json")
PYEOF

P=data/params_true.json
E=data/experiments
L=data/logs
synth --params $P --experiment $E/motor_off_4000.json             --out $L/motor_off_4000             --seed 1 --overwrite
synth --params $P --experiment $E/constant_rate_4000.json         --out $L/constant_rate_4000         --seed 2 --overwrite
synth --params $P --experiment $E/constant_rate_5000.json         --out $L/constant_rate_5000         --seed 3 --overwrite
synth --params $P --experiment $E/constant_rate_6000.json         --out $L/constant_rate_6000         --seed 4 --overwrite
synth --params $P --experiment $E/speed_loop_6dps_5000.json       --out $L/speed_loop_6dps_5000       --seed 5 --overwrite
synth --params $P --experiment $E/speed_step_4500.json            --out $L/speed_step_4500            --seed 6 --overwrite
synth --params $P --experiment $E/reversal_4500.json              --out $L/reversal_4500              --seed 7 --overwrite
synth --params $P --experiment $E/constant_rate_4000_mount66.json --out data/robustness/constant_rate_4000_mount66 --seed 2 --overwrite
