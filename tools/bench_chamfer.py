"""Benchmark THO's exact Chamfer distance alone against the plain scipy cKDTree baseline (`tho bench eval`
measures the whole evaluation against VisTracker's routines and a plain cKDTree pipeline).

    python tools/bench_chamfer.py [--frames 300 --samples 10000 --backend auto --threads N]

Times :func:`tho.metrics.chamfer_distance` over a sequence of ``--frames`` frames with
``--samples`` area-uniform surface samples per mesh (prediction and ground truth of a body-sized
surface), and, in the same run on the same points, the reference evaluations' computation: per
frame one ``cKDTree`` per point set, queried both ways. Prints both timings, their ratio and the
largest difference of the values (both are exact, so it should be round-off or zero). Surface
sampling is not timed.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from tho.metrics import chamfer_distance, sample_surface, surface_uniforms


def baseline(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """The reference code's Chamfer distance, frame by frame: ``[T, N, 3]`` x2 -> ``[T]``."""
    out = np.empty(len(pred))
    for t in range(len(pred)):
        out[t] = cKDTree(gt[t]).query(pred[t])[0].mean() + cKDTree(pred[t]).query(gt[t])[0].mean()
    return out


def body_sized_sequence(frames: int, samples: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Surface samples ``[T, N, 3]`` of a moving, body-sized ellipsoid and of a noisy prediction of it."""
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 10242 vertices, 20480 faces
    verts = torch.tensor(sphere.vertices) * torch.tensor([0.25, 0.9, 0.15], dtype=torch.float64)
    faces = torch.tensor(sphere.faces)
    t = torch.arange(frames, dtype=torch.float64)[:, None, None]
    gt = verts + torch.cat([0.01 * t, 0.05 * torch.sin(0.1 * t), 3.0 + 0 * t], dim=-1)
    g = torch.Generator().manual_seed(seed)
    pred = gt + 0.02 * torch.randn(gt.shape, generator=g, dtype=torch.float64)
    u_gt = surface_uniforms(samples, (seed, 0), (frames,))
    u_pred = surface_uniforms(samples, (seed, 1), (frames,))
    return sample_surface(pred, faces, u_pred), sample_surface(gt, faces, u_gt)


def best_times(methods: dict, repeat: int, cuda: bool) -> dict[str, tuple[float, np.ndarray]]:
    """Best wall time of each method over ``repeat`` rounds, the methods taking turns within a
    round so that load from other processes hits them alike; with the last values of each."""
    out: dict[str, tuple[float, np.ndarray]] = {}
    for _ in range(repeat):
        for name, fn in methods.items():
            if cuda:
                torch.cuda.synchronize()
            start = time.perf_counter()
            values = fn()
            if cuda:
                torch.cuda.synchronize()
            sec = time.perf_counter() - start
            best = out[name][0] if name in out else float("inf")
            out[name] = (min(sec, best), values)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--backend", choices=["auto", "kdtree", "cdist"], default="auto")
    parser.add_argument("--device", default="cpu", help="device of the points for THO's function (cpu, cuda)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: all the process may use)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs of each method; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()

    pred, gt = body_sized_sequence(args.frames, args.samples, args.seed)
    pred_np, gt_np = pred.numpy(), gt.numpy()
    pred_dev, gt_dev = pred.to(args.device), gt.to(args.device)
    cuda = pred_dev.is_cuda

    def ours_with(n: int):
        def run():
            torch.set_num_threads(n)
            try:
                return chamfer_distance(pred_dev, gt_dev, backend=args.backend).cpu().numpy()
            finally:
                torch.set_num_threads(threads)

        return run

    methods = {"scipy cKDTree loop (baseline)": lambda: baseline(pred_np, gt_np)}
    if threads > 1 and not cuda:
        methods["tho chamfer_distance, 1 thread"] = ours_with(1)
    methods[f"tho chamfer_distance, {threads} thr." if not cuda else "tho chamfer_distance (cuda)"] = ours_with(threads)
    times = best_times(methods, args.repeat, cuda)
    t_ref, ref = times["scipy cKDTree loop (baseline)"]

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(
        f"Chamfer distance, {args.frames} frames x {args.samples} samples per point set "
        f"(device {args.device}, backend {args.backend}, {cores} cores, best of {args.repeat} interleaved runs)"
    )
    print(f"{'method':<34}{'seconds':>9}{'ms/frame':>10}{'ratio':>8}{'max |diff| (m)':>16}")
    for name, (sec, values) in times.items():
        diff = float(np.abs(values - ref).max())
        print(f"{name:<34}{sec:>9.3f}{1000 * sec / args.frames:>10.2f}{t_ref / sec:>7.2f}x{diff:>16.1e}")
    print(f"ratio = baseline seconds / method seconds (> 1: faster); mean CD {ref.mean():.6f} m")


if __name__ == "__main__":
    main()
