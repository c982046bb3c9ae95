#!/usr/bin/env bash
# The GPU checks, ready for a CUDA machine (none has been lent to this project so far):
#
# 1. the paper's headline (Sec. 4, "Inference Speed"): DINOv3 ViT-L/16 (random weights: the speed
#    is the same) + the THO head on a 1430-frame sequence, bf16 and fp32. Goal: backbone + head
#    >= 400 FPS on one H100. Prints `tho bench`'s table, then that figure.
# 2. training throughput (`tho bench train`): steps/s, frames/s and FLOP/s (forward + backward)
#    against the GPU's matmul rate, at the paper's sizes (feature cache, batch 2 x 64 frames) with
#    the data excluded, and for the demo recipe with its loader included and excluded (is the
#    loader the bottleneck?), bf16 and fp32.
#
#     bash tools/bench_gpu.sh [OUT_DIR]        # after `make install TORCH_SPEC=<a CUDA torch>`
#
# About 6 minutes on an H100 (inference: two fresh subprocesses, warm-up included; training: 20
# steps per mode); writes OUT_DIR/gpu.json, OUT_DIR/train_full.json, OUT_DIR/train_demo.json
# (default runs/bench).
set -euo pipefail
dir="${1:-runs/bench}"
tho="${THO:-tho}"
python -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA device: this check needs a GPU')"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader || true
"$tho" bench --config full --device cuda --frames 1430 --precision bf16 fp32 --chunk 64 --repeats 3 --out "$dir/gpu.json"
python - "$dir/gpu.json" <<'PY'
import json, sys
report = json.load(open(sys.argv[1]))
for run in report["runs"]:
    m = run["modules"]
    seconds = m["backbone"]["seconds"] + m["THO head"]["seconds"]
    fps = run["frames"] / seconds
    verdict = "meets" if fps >= 400 else "misses"
    print(f"{run['precision']}: backbone + THO head {fps:.1f} FPS on {run['machine'].get('gpu', 'cuda')} "
          f"({verdict} the 400 FPS goal); whole pipeline {run['whole']['fps']:.1f} FPS")
PY
"$tho" bench train --config full --device cuda --precision bf16 fp32 --steps 20 --no-data --out "$dir/train_full.json"
"$tho" bench train --config demo --device cuda --precision bf16 fp32 --steps 20 --out "$dir/train_demo.json"
