#!/usr/bin/env bash
# The GPU check in one command: plant throughput at batch 1-65 536, node-perturbation and BPTT
# training throughput, a short training run on the device against the same run on the CPU, and
# the 40-target search, written to one JSON file (default device_check.json).
#
#   bash benchmarks/device_check.sh                                # --device cuda
#   bash benchmarks/device_check.sh --device cuda:1 --out gpu1.json
#   bash benchmarks/device_check.sh --device cpu --tiny --out /tmp/check.json   # a test of it
#
# Every option is benchmarks/device_check.py's (--help). PYTHON picks the interpreter (default:
# python3 on PATH, with neuromotor importable: pip install -e . or PYTHONPATH=$PWD).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
echo "device_check: $("$PY" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda, "gpus", torch.cuda.device_count())')"
if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
fi
exec "$PY" benchmarks/device_check.py "$@"
