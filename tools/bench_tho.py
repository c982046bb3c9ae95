"""THO's speed/memory benchmark and streaming-lookahead study; the same as ``tho bench``.

    python tools/bench_tho.py --config demo                      # 1430 frames, fp32 + bf16
    python tools/bench_tho.py --config full --skip backbone      # the paper's sizes on a CPU
    python tools/bench_tho.py --frames 1430 14300 --skip flops   # time / memory vs length
    python tools/bench_tho.py streaming --ckpt runs/demo/checkpoints/last.ckpt

Options: ``python tools/bench_tho.py --help`` (tho/bench/ documents what is measured, one module per kind).
"""

from __future__ import annotations

import sys

from tho.bench import main_bench

if __name__ == "__main__":
    sys.exit(main_bench(sys.argv[1:]))
