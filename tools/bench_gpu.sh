#!/usr/bin/env bash
# The GPU speed check of the paper's headline (Sec. 4, "Inference Speed"): DINOv3 ViT-L/16 (random
# weights: the speed is the same) + the THO head on a 1430-frame sequence, bf16 and fp32, on CUDA.
# Goal: backbone + head >= 400 FPS on one H100. Prints `tho bench`'s table, then that figure.
#
#     bash tools/bench_gpu.sh [OUT.json]        # after `make install TORCH_SPEC=<a CUDA torch>`
#
# About 3 minutes on an H100 (two fresh subprocesses, warm-up included); writes OUT.json
# (default runs/bench/gpu.json).
set -euo pipefail
out="${1:-runs/bench/gpu.json}"
tho="${THO:-tho}"
python -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 'no CUDA device: this check needs a GPU')"
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader || true
"$tho" bench --config full --device cuda --frames 1430 --precision bf16 fp32 --chunk 64 --repeats 3 --out "$out"
python - "$out" <<'EOF'
import json, sys
report = json.load(open(sys.argv[1]))
for run in report["runs"]:
    m = run["modules"]
    seconds = m["backbone"]["seconds"] + m["THO head"]["seconds"]
    fps = run["frames"] / seconds
    verdict = "meets" if fps >= 400 else "misses"
    print(f"{run['precision']}: backbone + THO head {fps:.1f} FPS on {run['machine'].get('gpu', 'cuda')} "
          f"({verdict} the 400 FPS goal); whole pipeline {run['whole']['fps']:.1f} FPS")
EOF
