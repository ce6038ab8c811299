#!/usr/bin/env bash
# `make results`: regenerate the frontend's data set, models and metrics, the flip decision's data set, model and
# thresholds, the sweep tables and figures (hours on 2 cores). Tools run as `python -m` modules: their console
# scripts live in the colcon install's lib/<package>/ (for `ros2 run`), not on PATH.
#
#   make results                                   # the whole chain, full sizes
#   SWEEP_EPISODES=360 FALSE_FLIP_HOURS=0.5 make results   # smaller (say so when you quote the numbers)
#   FRONTEND_EPISODES=40 TRAIN_EPOCHS=1 SWEEP_EPISODES=8 DEADTIME_EPISODES=4 FALSE_FLIP_HOURS=0.01 make results
#     # a quick run of the whole chain (~20 min). DECISION_EPISODES=N shortens the decision data set too, but its
#     # P(LOC | no flip) head needs no-flip failures to train on: the first 300 episodes of the design have none
#     # (the full 1440: 55 windows), and step 2 stops with that message.
#
# Writes the small outputs under docs/results/ (committed: metrics JSON, summary tables, the data set's seed
# and hash) and the large ones under data/ and out/ (git-ignored). Every step resumes or is idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
RES=docs/results
FRONTEND_DATA=${FRONTEND_DATA:-data/frontend/v3}
DATA=${DECISION_DATA:-data/frontend/decision_v3}
VAL_DATA=${DECISION_VAL_DATA:-data/frontend/decision_val2}
MODEL=src/btc_frontend/models/gru_decision.pt
SWEEP_EPISODES=${SWEEP_EPISODES:-}
FRONTEND_EPISODES=${FRONTEND_EPISODES:-1500}
DECISION_EPISODES=${DECISION_EPISODES:-}
TRAIN_EPOCHS=${TRAIN_EPOCHS:-}
DEADTIME_EPISODES=${DEADTIME_EPISODES:-240}
FALSE_FLIP_HOURS=${FALSE_FLIP_HOURS:-1}
mkdir -p "$RES" "$RES/decision_v3" out/results

echo "== 0/7 the frontend: data set (seed 0, sensor noise in half the episodes), both models, test-split metrics"
python -m btc_evaluation.generate_dataset --out "$FRONTEND_DATA" --episodes "$FRONTEND_EPISODES" --seed 0
python -m btc_frontend.train --data "$FRONTEND_DATA" --out src/btc_frontend/models/gru_attention.pt \
  ${TRAIN_EPOCHS:+--max-epochs $TRAIN_EPOCHS}
python -m btc_frontend.train --data "$FRONTEND_DATA" --architecture cnn_lstm_attention ${TRAIN_EPOCHS:+--max-epochs $TRAIN_EPOCHS} \
  --out src/btc_frontend/models/cnn_lstm_attention.pt
python -m btc_evaluation.evaluate_frontend --data "$FRONTEND_DATA" --split test --experiments --out out/frontend_eval \
  --models src/btc_frontend/models/gru_attention.pt src/btc_frontend/models/cnn_lstm_attention.pt
mkdir -p "$RES/frontend" && cp out/frontend_eval/metrics.md out/frontend_eval/*.json "$RES/frontend/" 2>/dev/null || true
cp out/frontend_eval/*.png "$RES/frontend/" 2>/dev/null || true

echo "== 1/7 decision data set (sweep design, seed 1, gusts + sensor noise, counterfactual labels, adaptive draws)"
python -m btc_evaluation.decision_dataset --out "$DATA" --seed 1 --stride-ticks 2 --only-flip-draws 10 \
  --boundary-draws 3 ${DECISION_EPISODES:+--episodes $DECISION_EPISODES}
python -m btc_evaluation.decision_report --data "$DATA" --md "$RES/decision_v3/composition.md" \
  --json "$RES/decision_v3/composition.json"
python - "$DATA" "$RES/decision_dataset.json" <<'EOF'
import hashlib, json, sys
from pathlib import Path
from btc_frontend.dataset import describe, episode_files, load_episodes
files = episode_files(sys.argv[1])
h = hashlib.sha256()
for f in files:
    h.update(f.read_bytes())
eps = load_episodes(sys.argv[1])
d = {"path": sys.argv[1], "seed": 1, "files": len(files), "sha256": h.hexdigest(), **describe(eps),
     "known_no_flip": int(eps.ticks["mask_no_flip"].sum()), "known_flip": int(eps.ticks["mask_flip"].sum())}
Path(sys.argv[2]).write_text(json.dumps(d, indent=1, default=str))
print(json.dumps(d, default=str))
EOF

echo "== 2/7 train the 2-output model (GRU + attention)"
python - "$DATA" "$MODEL" "$RES/gru_decision_metrics.json" "$TRAIN_EPOCHS" <<'EOF'
import json, sys
from pathlib import Path
from btc_frontend.params import load_train_params
from btc_frontend.train_decision import train_decision
import dataclasses
p = dataclasses.replace(load_train_params(), outputs=2)
if sys.argv[4]:
    p = dataclasses.replace(p, max_epochs=int(sys.argv[4]))
m = train_decision(sys.argv[1], sys.argv[2], p, command="make results")
Path(sys.argv[3]).write_text(json.dumps(m, indent=1, default=float))
EOF

echo "== 3/7 the advantage rule's margin / floor / hold / disturbance gate on a validation design, and the test split"
# impulse-free flights (the generator's held-NOMINAL flights with gusts, seed 7): 0 flips allowed there
python -m btc_evaluation.generate_dataset --out data/frontend/free_val --episodes 2000 --seed 7
# validation: a design of its own (seed 2, stage 1: 1440 episodes, 37 where only flipping survives), which the model
# never trained on; the data set's own validation split holds ~4 such design episodes (kept as a record)
python -m btc_evaluation.decision_dataset --out "$VAL_DATA" --seed 2 --stride-ticks 2 \
  ${DECISION_EPISODES:+--episodes $DECISION_EPISODES}
python -m btc_evaluation.decision_threshold --data "$VAL_DATA" --model "$MODEL" --split all --free-data data/frontend/free_val \
  --json "$RES/decision_threshold_val.json"
python -m btc_evaluation.decision_threshold --data "$DATA" --model "$MODEL" --split val --free-data data/frontend/free_val \
  --json "$RES/decision_threshold_val_split.json"
python -m btc_evaluation.decision_threshold --data "$DATA" --model "$MODEL" --split test --json "$RES/decision_threshold_test.json"
python - "$RES/decision_threshold_val.json" src/btc_controller/config/btc_controller.yaml <<'EOF'
import json, re, sys
from pathlib import Path
choice = json.loads(Path(sys.argv[1]).read_text())["choice"]
path = Path(sys.argv[2])
text = path.read_text()
from btc_evaluation.decision_threshold import THRESHOLD_KEYS
for key in THRESHOLD_KEYS:  # the package YAML keeps its comments
    text, n = re.subn(rf"^(\s+{key}:) .*$", rf"\g<1> {choice[key]}", text, count=1, flags=re.M)
    assert n == 1, key
path.write_text(text)
print("supervisor thresholds in", path, {k: choice[k] for k in THRESHOLD_KEYS})
EOF

echo "== 4/7 Exp 1 / Exp 2: the decision variable on the paper's experiments"
python - "$MODEL" "$RES/experiments_decision.json" <<'EOF'
import json, sys
from pathlib import Path
from btc_controller.params import load_controller_params
from btc_evaluation.experiments import run_decision_experiments
from btc_frontend.fast import FastRiskPredictor
from btc_frontend.model_file import load_model_file
lm = load_model_file(sys.argv[1])
sup = load_controller_params().supervisor
tr = run_decision_experiments(FastRiskPredictor(lm), lm.config.window_steps, lm.config.stride)
out = {k: t.summary(sup.flip_margin, sup.advantage_risk_floor) for k, t in tr.items()}
Path(sys.argv[2]).write_text(json.dumps(out, indent=1))
print(json.dumps(out, indent=1))
EOF

echo "== 5/7 safety sweep (default design, gusts + sensor noise, every controller)"
python -m btc_evaluation.sweep --out out/results/sweep --gusts --sensor-noise ${SWEEP_EPISODES:+--episodes $SWEEP_EPISODES}
mkdir -p "$RES/sweep" && cp out/results/sweep/summary.md out/results/sweep/sweep.json "$RES/sweep/"
cp -r out/results/sweep/figures "$RES/sweep/" 2>/dev/null || true
python bench/bench_nothing_survives.py --sweep out/results/sweep --fly 40 --json "$RES/sweep/nothing_survives.json"
python bench/bench_decision_latency.py --sweep out/results/sweep --json "$RES/sweep/decision_latency.json" \
  --figure "$RES/sweep/decision_latency.png"
mkdir -p "$RES/bound_luck"
python bench/bench_bound_luck.py --sweep out/results/sweep --replicates 8 --json "$RES/bound_luck/bound_luck.json" \
  --figure "$RES/bound_luck/bound_luck.png"
python -m btc_evaluation.sweep --out out/results/airframe_heavy --gusts --sensor-noise \
  --vehicle-config docs/results/airframe_heavy/vehicle.yaml --episodes "${AIRFRAME_EPISODES:-360}"
cp out/results/airframe_heavy/summary.md "$RES/airframe_heavy/summary.md"
for dt in 0.0 0.025 0.05 0.1; do
  python -m btc_evaluation.sweep --out "out/results/deadtime_$dt" --episodes "$DEADTIME_EPISODES" --gusts --sensor-noise \
    --reversal-dead-time "$dt" --controllers mpc_adrc_uni mpc_adrc_signed btc_decision btc_oracle
  mkdir -p "$RES/deadtime" && cp "out/results/deadtime_$dt/summary.md" "$RES/deadtime/summary_$dt.md"
done

echo "== 6/7 impulse-free flight: false flips per hour"
python bench/bench_false_flips.py --hours "$FALSE_FLIP_HOURS"
cp bench/out/bench_false_flips.json "$RES/false_flips.json"

echo "== 7/7 leave one class out: the decision trained without hits from above / rotor-tip strikes, swept on them"
for h in direction=above point=tip; do
  python -m btc_evaluation.leave_one_out --data "$DATA" --hold-out "$h" --out "out/loo/${h#*=}" \
    --validation-data "$VAL_DATA" --free-data data/frontend/free_val --episodes "${LOO_EPISODES:-240}" \
    ${TRAIN_EPOCHS:+--max-epochs $TRAIN_EPOCHS}
  mkdir -p "$RES/loo/${h#*=}" && cp "out/loo/${h#*=}/sweep/summary.md" "out/loo/${h#*=}/threshold_val.json" "$RES/loo/${h#*=}/"
done
echo "results in $RES"
