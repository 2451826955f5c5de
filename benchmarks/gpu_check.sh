#!/usr/bin/env bash
# Issue 23's GPU figures in one short call on a lent CUDA machine whose python3 has PyTorch and
# transformers (the device tool's image): XR-2's chunk latency in bf16, the paper-size expert with
# and without K/V reuse (target: under 50 ms for 5 steps on an H100) and the whole paper model.
#
#   make gpu-wheels                  # here: the packages that image lacks, into .whl/ (ignored by git)
#   bash benchmarks/gpu_check.sh     # there, with .whl carried; figures also in $OUT (default /tmp/umi2robot-gpu)
#   PYTHON=.venv/bin/python bash benchmarks/gpu_check.sh --full --dtype bfloat16 --repeats 1   # the same path on a CPU
#
# Arguments, when given, replace bench_model.py's default ones (--device cuda --full).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if compgen -G ".whl/*.whl" > /dev/null; then
  "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/umi2robot-site .whl/*.whl
  export PYTHONPATH=/tmp/umi2robot-site
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
out="${OUT:-/tmp/umi2robot-gpu}"
mkdir -p "$out"
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(--device cuda --full)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || echo "no nvidia-smi"
  "$PYTHON" -c "import torch, transformers; print('torch', torch.__version__, '| transformers', transformers.__version__)"
} | tee "$out/machine.txt"
cd benchmarks
"$PYTHON" bench_model.py "${args[@]}" 2>&1 | tee "$out/bench_model.txt"
