"""``tho bench``: THO's speed and memory benchmark, and the streaming-lookahead accuracy study.

Speed (``tho bench [speed]``), after the paper's "Inference Speed of Individual Modules" (Sec. 4,
a 1430-frame sequence): one synthetic sequence runs through the real pipeline and every stage is
timed on its own:

- ``prior loading``: reading a GVHMR-format ``hmr4d_results.pt`` of the sequence's length (written
  to a temporary folder first) with the ``gvhmr`` prior plugin;
- ``crop``: the interaction-centric crop of every full-size frame (``tho.data.crop``) and the
  upload of the chunk to the device;
- ``backbone``: the frozen backbone (DINOv3 ViT-L/16 with random weights for ``--config full``:
  the speed is the same; the stand-in ViT for ``--config demo``);
- ``THO head``: vertex encoder, SCAT, tokenizer, TIAT and the heads, run as exact chunked
  inference (:func:`tho.inference.predict_chunked`'s engine), with its own breakdown;
- ``body model``: the SMPL-H LBS of the prior geometry and of the output meshes (the world's
  procedural SMPL-H body; the speed is that of any SMPL-H file).

Also reported: the head's FLOPs (``torch.utils.flop_counter.FlopCounterMode``, one extra pass),
its achieved FLOP/s as a fraction of the machine's matmul rate measured in the same run (the
best of many large matmuls of the same dtype, right before and after the timed pass: the
better of the two; with ``--repeats N`` the fastest of N passes is reported), and the peak
memory of the inference phase: ``torch.cuda.max_memory_allocated`` on CUDA; on CPU the
process's peak resident set (``VmHWM``,
reset through ``/proc/self/clear_refs`` when inference starts), each measurement in a fresh
subprocess so that no run inherits another's allocator state, with glibc returning freed blocks
to the OS (``MALLOC_MMAP_THRESHOLD_=65536`` unless set) so that RSS counts live memory. fp32 and bf16 (autocast; the
DINOv3 backbone runs in the same precision) on CPU here and on CUDA when present. A table is
printed and the figures are written as JSON (atomically).

Streaming (``tho bench streaming --ckpt CKPT``): for several lookaheads, the error of streaming
results against offline results and the ground truth on the test sequences of the checkpoint's
recipe (:func:`tho.inference.lookahead_errors`).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator, Optional

# numpy and torch are imported where they are used: `tho --help` builds this parser without them

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
CONFIGS = {"demo": "demo.yaml", "full": "full.yaml"}
PAPER_FRAMES = 1430  # the paper's timing sequence
SKIPPABLE = ("prior", "crop", "backbone", "flops")
BEHAVE_IMAGE = (2048, 1536)  # full-frame size when the recipe does not give one (BEHAVE Kinect colour)
HEAD_PARTS = ("encoder", "spatial", "tokenizer", "temporal", "human_head", "object_head")
MODULE_ROWS = ("prior loading", "crop", "backbone", "THO head", "body model")


# --------------------------------------------------------------------------- configuration
def load_setup(config: str, recipe: Optional[str], precision: str) -> dict[str, Any]:
    """The model node, crop size, full-frame size and object tokens of a recipe, for a benchmark.

    A DINOv3 backbone is switched to random weights (``random_init``) in ``precision``.
    """
    from omegaconf import OmegaConf

    from tho.config import load_recipe

    path = Path(recipe) if recipe else RECIPES / CONFIGS[config]
    if not path.is_file():
        choices = "|".join(CONFIGS)
        raise FileNotFoundError(f"benchmark recipe {path} does not exist (--recipe PATH or --config {choices})")
    cfg = OmegaConf.to_container(load_recipe(path, validate=False), resolve=True)
    model = cfg["model"]
    if model.get("backbone", {}).get("name") == "dinov3":
        model["backbone"] = {"name": "dinov3", "variant": model["backbone"].get("variant", "vitl16"),
                             "random_init": True, "precision": precision}
    data = cfg.get("data", {})
    return {
        "recipe": str(path),
        "model": model,
        "crop_size": int(data.get("crop", {}).get("size", 512)),
        "image_size": (int(data.get("width", BEHAVE_IMAGE[0])), int(data.get("height", BEHAVE_IMAGE[1]))),
        "object_tokens": int(data.get("object_tokens", 64)),
    }


@functools.lru_cache(maxsize=1)
def _synthetic_body_arrays() -> dict[str, Any]:
    from tho import smpl_io
    from tho.synth.body import model_arrays

    return smpl_io.normalize_model(model_arrays("neutral"), "<synthetic SMPLH_NEUTRAL>", "smplh")


def synthetic_body_model() -> torch.nn.Module:
    """The synthetic world's procedural SMPL-H body (neutral), through the public BodyModel."""
    from tho.body_model import BodyModel

    return BodyModel({"neutral": _synthetic_body_arrays()}, model_type="smplh")


def cached_features(out_channels: int, stride: int) -> "torch.nn.Module":
    """The backbone of a run that skips it: THONet reads ``features [B, T, C, h, w]`` from the
    batch (its feature-cache path), so the backbone's weights never take memory."""
    from torch import nn

    class CachedFeatures(nn.Module):
        frozen = True

        def forward(self, rgb):
            raise RuntimeError("the backbone is skipped in this benchmark: batches must carry 'features'")

    module = CachedFeatures()
    module.out_channels, module.stride = out_channels, stride
    return module


def build_net(model_node: dict, body_model: torch.nn.Module, *, skip_backbone: bool) -> torch.nn.Module:
    """THONet of ``model_node``; with ``skip_backbone`` its backbone is only sized (on the meta
    device) and replaced by :func:`cached_features`."""
    import torch

    from tho import registry
    from tho.model import THONet, build_thonet, validate_model_config

    if not skip_backbone:
        return build_thonet(model_node, body_model=body_model)
    cfg = validate_model_config(model_node)
    with torch.device("meta"):
        sized = registry.build("backbone", cfg.backbone, path="model.backbone")
    return THONet(
        cfg,
        backbone=cached_features(int(sized.out_channels), int(sized.stride)),
        spatial=registry.build("spatial", cfg.spatial, path="model.spatial", dim=cfg.dim),
        temporal=registry.build("temporal", cfg.temporal, path="model.temporal", dim=cfg.dim),
        body_model=body_model,
    )


def resolve_device(name: str) -> torch.device:
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SystemExit("tho bench: --device cuda, but torch sees no CUDA device")
    return torch.device(name)


def _sync(device: torch.device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


# --------------------------------------------------------------------------- machine
def matmul_rate(
    device: torch.device, dtype: torch.dtype, n: Optional[int] = None, repeats: Optional[int] = None
) -> float:
    """Best FLOP/s of an ``n x n @ n x n`` matmul in ``dtype`` (``2 n^3`` FLOPs) after a warm-up:
    the machine's attainable rate. Many short repeats on a CPU, where other processes share the
    cores: the best of them is the rate of a quiet moment."""
    import torch

    n = n or (8192 if device.type == "cuda" else 2048)
    repeats = repeats or (5 if device.type == "cuda" else 10)
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)
    best = float("inf")
    for i in range(repeats + 1):
        _sync(device)
        t0 = time.perf_counter()
        torch.mm(a, b)
        _sync(device)
        if i:  # the first call warms the kernels up
            best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best


def machine_info(device: torch.device) -> dict[str, Any]:
    import torch

    info = {"device": str(device), "torch": torch.__version__, "threads": torch.get_num_threads(),
            "cpu": platform.processor() or platform.machine()}
    with contextlib.suppress(OSError):  # a shared machine's other work slows every figure down
        info["load_average_1min"] = os.getloadavg()[0]
    if device.type == "cpu":  # what the peak RSS means depends on it (see _measure_env)
        info["malloc_mmap_threshold"] = os.environ.get("MALLOC_MMAP_THRESHOLD_")
    with contextlib.suppress(OSError):  # no /proc (macOS, Windows): keep platform's name
        names = re.findall(r"model name\s*:\s*(.+)", Path("/proc/cpuinfo").read_text())
        if names:
            info["cpu"] = names[0].strip()
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
    return info


class PeakMemory:
    """Peak memory of a phase: CUDA allocator peak, or the process's peak resident set on CPU."""

    def __init__(self, device: torch.device):
        self.device = device

    def start(self) -> None:
        import torch

        if self.device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(self.device)
            return
        with contextlib.suppress(OSError):  # resets VmHWM to the current RSS (Linux >= 4.0)
            Path("/proc/self/clear_refs").write_text("5")

    def peak(self) -> dict[str, Any]:
        import torch

        if self.device.type == "cuda":
            return {"bytes": int(torch.cuda.max_memory_allocated(self.device)), "kind": "cuda max_memory_allocated"}
        try:
            kib = int(re.search(r"VmHWM:\s+(\d+)", Path("/proc/self/status").read_text()).group(1))
            return {"bytes": kib * 1024, "kind": "peak RSS of the inference phase (VmHWM)"}
        except (OSError, AttributeError):
            import resource

            kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            return {"bytes": kib * 1024, "kind": "peak RSS of the process (ru_maxrss)"}


# --------------------------------------------------------------------------- synthetic inputs
def camera(image_size: tuple[int, int]) -> np.ndarray:
    """GVHMR's default intrinsics: focal = image diagonal, principal point at the centre."""
    import numpy as np

    W, H = image_size
    f = float(np.hypot(W, H))
    return np.array([[f, 0.0, W / 2], [0.0, f, H / 2], [0.0, 0.0, 1.0]], dtype=np.float32)


def write_gvhmr_result(path: Path, frames: int, K: np.ndarray, seed: int = 0) -> None:
    """A plausible static-camera GVHMR result: a person 3 m away, upright, swaying and moving."""
    import numpy as np
    import torch

    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float32)[:, None] / 30.0
    body_pose = 0.15 * np.sin(t * rng.uniform(0.5, 2.0, 63) + rng.uniform(0, 6.3, 63))
    global_orient = np.concatenate([np.full_like(t, np.pi), 0.2 * np.sin(0.3 * t), np.zeros_like(t)], axis=1)
    transl = np.concatenate([0.5 * np.sin(0.2 * t), 0.1 + 0.02 * np.sin(t), 3.0 + 0.3 * np.cos(0.2 * t)], axis=1)
    params = {
        "body_pose": torch.from_numpy(body_pose.astype(np.float32)),
        "betas": torch.from_numpy(np.repeat(rng.normal(0, 0.5, (1, 10)), frames, 0).astype(np.float32)),
        "global_orient": torch.from_numpy(global_orient.astype(np.float32)),
        "transl": torch.from_numpy(transl.astype(np.float32)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"smpl_params_global": params, "smpl_params_incam": params,
                "K_fullimg": torch.from_numpy(np.repeat(K[None], frames, 0))}, path)


def load_prior(results_dir: Path, video: str, frames: int, K: np.ndarray, image_size: tuple[int, int],
               body_model: torch.nn.Module) -> dict[str, np.ndarray]:
    """The ``gvhmr`` prior plugin on a record of the whole video: what a real run reads."""
    import numpy as np

    from tho.data.record import SequenceRecord
    from tho.registry import build

    prior = build("human_prior", {"name": "gvhmr", "results_dir": str(results_dir)}, body_model=body_model)
    empty = [""] * frames
    record = SequenceRecord(
        name=video, category="bench", gender="neutral", frame_ids=[str(i) for i in range(frames)],
        image_paths=empty, human_mask_paths=empty, object_mask_paths=empty, K=K, image_size=image_size,
        template_root="", source_index=np.arange(frames), num_source_frames=frames,
    )
    return prior(record)


class FrameSource:
    """The sequence as consecutive chunks in the push format of :class:`tho.inference.StreamingTHO`.

    Every frame is cut from a full-size frame with the data pipeline's crop ops (``crop=True``;
    the time goes to ``crop_seconds``) or reuses one random crop; ``features`` (``(C, h)``) adds
    random backbone features so that the backbone is skipped (a feature cache), in
    ``features_dtype`` (the backbone's: bf16 for a bf16 run).
    """

    def __init__(self, prior: dict[str, np.ndarray], K: np.ndarray, image_size: tuple[int, int], crop_size: int,
                 object_tokens: int, chunk: int, device: torch.device, *, crop: bool = True,
                 features: Optional[tuple[int, int]] = None, features_dtype: Optional[torch.dtype] = None,
                 frames: Optional[int] = None, seed: int = 0):
        import numpy as np
        import torch

        from tho.data.config import CropConfig

        self.prior, self.K, self.image_size, self.S = prior, K, image_size, crop_size
        self.frames = len(prior["transl"]) if frames is None else frames
        self.chunk, self.device, self.crop = chunk, device, crop
        self.crop_cfg = CropConfig(size=crop_size)
        self.crop_seconds = 0.0
        g = torch.Generator().manual_seed(seed)
        rng = np.random.default_rng(seed)
        W, H = image_size
        self.rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        # static masks: a person-sized box and an object beside it (the crop's cost is the same)
        self.human_mask = np.zeros((H, W), np.uint8)
        self.human_mask[H // 5 : H * 9 // 10, W * 2 // 5 : W * 3 // 5] = 255
        self.object_mask = np.zeros((H, W), np.uint8)
        self.object_mask[H // 2 : H * 7 // 10, W * 3 // 5 : W * 7 // 10] = 255
        self.fixed_crop = torch.randint(0, 256, (5, crop_size, crop_size), dtype=torch.uint8, generator=g)
        self.features = None
        if features is not None:
            C, h = features
            # laid out as a ViT emits them: the token sequence viewed as a map (channels-last memory)
            from tho.nn import tokens_as_map

            tokens = torch.randn(1, chunk, h * h, C, generator=g).to(device, features_dtype or torch.float32)
            self.features = tokens_as_map(tokens, (h, h))  # [1, chunk, C, h, h]
        self.sequence = {
            "obj_points": (0.15 * torch.randn(1, object_tokens, 3, generator=g)).to(device),
            "obj_verts": (0.15 * torch.randn(1, 1000, 3, generator=g)).to(device),
            "gender": torch.zeros(1, dtype=torch.long, device=device),
            "image_size": torch.tensor([[float(W), float(H)]], device=device),
        }

    def _crops(self, start: int, stop: int) -> tuple[torch.Tensor, np.ndarray]:
        import numpy as np
        import torch

        from tho.data.crop import crop_box, crop_frame
        from tho.geometry import project

        t = stop - start
        if not self.crop:
            W, H = self.image_size
            box = np.array([W / 2, H / 2, min(W, H) / 2], np.float32)
            return self.fixed_crop.expand(t, *self.fixed_crop.shape), np.repeat(box[None], t, 0)
        pelvis = project(self.K, self.prior["transl"][start:stop, None])[:, 0]  # [t, 2]
        crops = np.empty((t, 5, self.S, self.S), np.uint8)
        boxes = np.empty((t, 3), np.float32)
        for i in range(t):
            boxes[i] = crop_box(self.crop_cfg, pelvis[i], self.human_mask, self.object_mask, self.image_size)
            crops[i] = crop_frame(self.rgb, self.human_mask, self.object_mask, boxes[i], self.S)
        return torch.from_numpy(crops), boxes

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        import torch

        from tho.geometry import crop_intrinsics

        dev = self.device
        for start in range(0, self.frames, self.chunk):
            stop = min(start + self.chunk, self.frames)
            t0 = time.perf_counter()
            crops, boxes = self._crops(start, stop)
            K = torch.from_numpy(self.K).expand(stop - start, 3, 3)
            box = torch.from_numpy(boxes)
            chunk = {
                "crops": crops[None].to(dev),
                "K_crop": crop_intrinsics(K, box, self.S)[None].to(dev),
                "K": K[None].to(dev),
                "box": box[None].to(dev),
                "frame_index": torch.arange(start, stop, device=dev)[None],
                **{f"prior_{k}": torch.from_numpy(self.prior[k][start:stop])[None].to(dev)
                   for k in ("global_orient", "body_pose", "betas", "transl")},
            }
            _sync(dev)
            self.crop_seconds += time.perf_counter() - t0
            if self.features is not None:
                chunk["features"] = self.features[:, : stop - start]
            yield {**self.sequence, **chunk} if start == 0 else chunk


# --------------------------------------------------------------------------- timing
class ModuleClock:
    """Wall time spent in each of some modules' ``forward`` (device-synchronised hooks)."""

    def __init__(self, modules: dict[str, torch.nn.Module], device: torch.device):
        self.device = device
        self.seconds = {name: 0.0 for name in modules}
        self._t0: dict[str, float] = {}
        self._handles = []
        for name, module in modules.items():
            self._handles.append(module.register_forward_pre_hook(self._enter(name)))
            self._handles.append(module.register_forward_hook(self._leave(name)))

    def _enter(self, name: str):
        def hook(module, args):
            _sync(self.device)
            self._t0[name] = time.perf_counter()
        return hook

    def _leave(self, name: str):
        def hook(module, args, out):
            _sync(self.device)
            self.seconds[name] += time.perf_counter() - self._t0.pop(name)
        return hook

    def close(self) -> None:
        for h in self._handles:
            h.remove()


def _autocast(device: torch.device, precision: str):
    import torch

    return torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def run_stream(net: torch.nn.Module, source, *, hop: int, device: torch.device, precision: str,
               vertices: bool) -> float:
    """Seconds spent inside the streaming engine over ``source`` (results are dropped)."""
    from tho.inference import StreamingTHO

    stream = StreamingTHO(net, hop=hop, vertices=vertices)
    spent = 0.0
    with _autocast(device, precision):
        for chunk in source:
            t0 = time.perf_counter()
            stream.push(chunk)
            _sync(device)
            spent += time.perf_counter() - t0
        t0 = time.perf_counter()
        stream.flush()
        _sync(device)
    return spent + time.perf_counter() - t0


def head_flops(net: torch.nn.Module, source, *, hop: int, device: torch.device, precision: str) -> dict:
    """FLOPs of the THO head over ``source`` (backbone skipped by ``source``'s features, body
    model subtracted), per head part; CPU attention kernels counted like the CUDA ones."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode, sdpa_flop_count

    def cpu_sdpa(q, k, v, *args, out_shape=None, **kwargs):
        return sdpa_flop_count(q, k, v)

    mapping = {torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: cpu_sdpa}
    with FlopCounterMode(display=False, custom_mapping=mapping) as counter:
        run_stream(net, source, hop=hop, device=device, precision=precision, vertices=False)
    per_module = {name: sum(ops.values()) for name, ops in counter.get_flop_counts().items()}
    parts = {name: per_module.get(type(getattr(net, name)).__name__, 0) for name in HEAD_PARTS}
    body = per_module.get(type(net.body_model).__name__, 0)
    return {"total": per_module.get("Global", 0) - body, "parts": parts}


# --------------------------------------------------------------------------- one measurement
def bench_once(config: str, recipe: Optional[str], precision: str, frames: int, *, device: torch.device,
               chunk: int, hop: Optional[int], skip: tuple[str, ...], repeats: int = 1,
               seed: int = 0) -> dict[str, Any]:
    """All figures of one (configuration, precision, length) in this process; the timings are
    those of the fastest of ``repeats`` passes, set against the matmul rate measured around it."""
    import torch

    from tho.inference import default_hop

    setup = load_setup(config, recipe, precision)
    torch.manual_seed(seed)
    body = synthetic_body_model().to(device)
    net = build_net(setup["model"], body, skip_backbone="backbone" in skip).eval().to(device)
    hop = hop or default_hop(net.temporal)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    K = camera(setup["image_size"])
    C, stride = net.backbone.out_channels, net.encoder.stride
    feats = (C, setup["crop_size"] // stride) if "backbone" in skip else None
    common = dict(K=K, image_size=setup["image_size"], crop_size=setup["crop_size"],
                  object_tokens=setup["object_tokens"], chunk=chunk, device=device, features_dtype=dtype)

    with tempfile.TemporaryDirectory(prefix="tho-bench-") as tmp:
        write_gvhmr_result(Path(tmp) / "bench" / "hmr4d_results.pt", frames, K, seed)
        t0 = time.perf_counter()
        prior = load_prior(Path(tmp), "bench", frames, K, setup["image_size"], body)
        prior_s = time.perf_counter() - t0

    # warm-up: kernels, allocator pools, oneDNN primitives (not timed)
    warm = FrameSource(prior, crop="crop" not in skip, features=feats, frames=min(frames, 2 * chunk), **common)
    run_stream(net, warm, hop=hop, device=device, precision=precision, vertices=True)

    memory = PeakMemory(device)
    memory.start()
    # the matmul rate is measured right before and after every pass: a shared machine's speed
    # drifts (one core's bf16 rate was seen anywhere from 360 to 1340 GFLOP/s within minutes),
    # so each pass is compared with the better of the two rates around it
    rates = [matmul_rate(device, dtype)]
    best = None  # (engine seconds, wall seconds, module clock, source, rate) of the fastest pass
    for _ in range(repeats):
        clock = ModuleClock({"backbone": net.backbone, "body model": body,
                             **{name: getattr(net, name) for name in HEAD_PARTS}}, device)
        source = FrameSource(prior, crop="crop" not in skip, features=feats, **common)
        t0 = time.perf_counter()
        engine_s = run_stream(net, source, hop=hop, device=device, precision=precision, vertices=True)
        wall_s = time.perf_counter() - t0
        clock.close()
        rates.append(matmul_rate(device, dtype))
        if best is None or engine_s < best[0]:
            best = (engine_s, wall_s, clock, source, max(rates[-2:]))
    engine_s, wall_s, clock, source, rate = best
    peak = memory.peak()

    head_s = engine_s - clock.seconds["backbone"] - clock.seconds["body model"]
    seconds = {"prior loading": None if "prior" in skip else prior_s,
               "crop": None if "crop" in skip else source.crop_seconds,
               "backbone": None if "backbone" in skip else clock.seconds["backbone"],
               "THO head": head_s, "body model": clock.seconds["body model"]}
    parts = {name: clock.seconds[name] for name in HEAD_PARTS}
    parts["glue"] = head_s - sum(parts.values())
    result = {
        "config": config, "recipe": setup["recipe"], "precision": precision, "frames": frames, "chunk": chunk,
        "hop": hop, "skip": list(skip), "repeats": repeats, "machine": machine_info(device),
        "modules": {k: {"seconds": v, "fps": None if v is None else frames / v} for k, v in seconds.items()},
        "head_parts_seconds": parts,
        "whole": _whole(seconds, frames),
        "wall_seconds": wall_s + (0.0 if "prior" in skip else prior_s),
        "matmul_flops_per_s": rate,
        "matmul_flops_per_s_range": [min(rates), max(rates)],
        "peak_memory": peak,
    }
    if "flops" not in skip:
        counted = FrameSource(prior, crop=False, features=(C, setup["crop_size"] // stride), **common)
        flops = head_flops(net, counted, hop=hop, device=device, precision=precision)
        achieved = flops["total"] / head_s
        result["head_flops"] = flops
        result["head_flops_per_frame"] = flops["total"] / frames
        result["head_flops_per_s"] = achieved
        result["head_fraction_of_matmul"] = achieved / rate
    return result


def _whole(seconds: dict[str, Optional[float]], frames: int) -> dict[str, Any]:
    measured = {k: v for k, v in seconds.items() if v is not None}
    total = sum(measured.values())
    return {"seconds": total, "fps": frames / total, "excludes": [k for k, v in seconds.items() if v is None]}


# --------------------------------------------------------------------------- reporting
def _fmt(x: Optional[float], spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _range(r: dict[str, Any]) -> str:
    lo, hi = r.get("matmul_flops_per_s_range", (r["matmul_flops_per_s"],) * 2)
    return f"{lo / 1e9:.0f}-{hi / 1e9:.0f} GFLOP/s over the run"


def format_table(results: list[dict[str, Any]]) -> str:
    """One block per measurement, then the length ratios."""
    lines = []
    for r in results:
        m = r["machine"]
        load = f", load {m['load_average_1min']:.1f}" if "load_average_1min" in m else ""
        where = f"{m['device']} ({m.get('gpu', m['cpu'])}, {m['threads']} threads{load})"
        passes = r.get("repeats", 1)
        best = f" | best of {passes} passes" if passes > 1 else ""
        lines.append(f"== {r['config']} | {r['precision']} | {r['frames']} frames | {where}{best}")
        lines.append(f"{'module':<16}{'seconds':>10}{'FPS':>12}")
        for name in MODULE_ROWS:
            v = r["modules"][name]
            lines.append(f"{name:<16}{_fmt(v['seconds'], '10.3f')}{_fmt(v['fps'], '12.1f')}"
                         + ("   (skipped)" if v["seconds"] is None else ""))
        w = r["whole"]
        excl = f"   (without {', '.join(w['excludes'])})" if w["excludes"] else ""
        lines.append(f"{'whole':<16}{w['seconds']:>10.3f}{w['fps']:>12.1f}{excl}")
        parts = ", ".join(f"{k} {v:.3f}" for k, v in r["head_parts_seconds"].items())
        lines.append(f"head parts (s): {parts}")
        rate = r["matmul_flops_per_s"]
        if "head_flops" in r:
            lines.append(f"head: {r['head_flops_per_frame'] / 1e9:.3f} GFLOP/frame, {r['head_flops_per_s'] / 1e9:.1f} "
                         f"GFLOP/s = {100 * r['head_fraction_of_matmul']:.1f}% of the {r['precision']} matmul rate "
                         f"({rate / 1e9:.1f} GFLOP/s around the pass; {_range(r)})")
        else:
            lines.append(f"{r['precision']} matmul rate: {rate / 1e9:.1f} GFLOP/s (head FLOPs skipped)")
        pk = r["peak_memory"]
        lines.append(f"peak memory: {pk['bytes'] / 2**20:.1f} MiB ({pk['kind']})")
        lines.append("")
    lines += [f"{k}: {v:.3f}" for k, v in length_ratios(results).items()]
    return "\n".join(lines).rstrip() + "\n"


def length_ratios(results: list[dict[str, Any]]) -> dict[str, float]:
    """Time and peak-memory ratios of each longer run to the shortest of the same config/precision."""
    out = {}
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["config"], r["precision"]), []).append(r)
    for (config, precision), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["frames"])
        base = rs[0]
        for r in rs[1:]:
            tag = f"{config}/{precision} {r['frames']} vs {base['frames']} frames"
            out[f"{tag}: time ratio"] = r["whole"]["seconds"] / base["whole"]["seconds"]
            out[f"{tag}: peak memory ratio"] = r["peak_memory"]["bytes"] / base["peak_memory"]["bytes"]
    return out


def write_json(path: Path, payload: Any) -> None:
    from tho.run import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


# --------------------------------------------------------------------------- CLI
def add_bench_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``tho bench`` (and ``tools/bench_tho.py``)."""
    parser.add_argument("mode", nargs="?", choices=("speed", "streaming"), default="speed",
                        help="speed/memory benchmark (default) or the streaming-lookahead accuracy study")
    parser.add_argument("--config", choices=sorted(CONFIGS), default="demo",
                        help="demo: recipes/demo.yaml's sizes; full: the paper's (DINOv3 ViT-L/16 with random "
                        "weights, 512 crops)")
    parser.add_argument("--recipe", default=None, help="benchmark this recipe's model instead of --config's")
    parser.add_argument("--frames", type=int, nargs="+", default=[PAPER_FRAMES],
                        help=f"sequence length(s); several give time/memory ratios (default {PAPER_FRAMES})")
    parser.add_argument("--precision", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"])
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    parser.add_argument("--skip", default="", help=f"comma-separated stages not to run: {','.join(SKIPPABLE)} "
                        "(skipping the backbone feeds random feature maps, as a feature cache would)")
    parser.add_argument("--threads", type=int, default=0, help="CPU threads for torch (0 = torch's default)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="timed passes per measurement; the fastest is reported (on a shared machine, the "
                        "figure of a quiet moment, as the matmul rate is)")
    parser.add_argument("--chunk", type=int, default=32, help="frames per input chunk (crops held at once)")
    parser.add_argument("--hop", type=int, default=None, help="outputs per temporal pass (default max(256, 2R))")
    parser.add_argument("--in-process", action="store_true",
                        help="measure in this process instead of one fresh subprocess per measurement")
    parser.add_argument("--out", default=None, help="JSON output (default runs/bench/<mode>_<config>.json)")
    parser.add_argument("--ckpt", default=None, help="streaming: the checkpoint to study")
    parser.add_argument("--lookaheads", type=int, nargs="+", default=None,
                        help="streaming: lookaheads in frames (default 0, R/8, R/4, R/2, R)")
    parser.add_argument("--sequences", type=int, default=0, help="streaming: test sequences to use (0 = all)")
    return parser


def _skips(text: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in items if s not in SKIPPABLE]
    if bad:
        raise SystemExit(f"tho bench: --skip {bad[0]!r} is not a stage; choose from {', '.join(SKIPPABLE)}")
    return items


def _measure_env() -> dict[str, str]:
    """The measurement subprocess's environment: glibc returns freed blocks above 64 KiB to the
    OS (``MALLOC_MMAP_THRESHOLD_``, unless the caller set it), so that peak RSS counts what
    inference holds, as CUDA's ``max_memory_allocated`` does, not freed heap glibc keeps (which
    grows with run length: 1.2-1.3x from 1,430 to 14,300 frames in bf16, against 1.08x)."""
    env = dict(os.environ)
    env.setdefault("MALLOC_MMAP_THRESHOLD_", "65536")
    return env


def _measure_in_subprocess(args: argparse.Namespace, precision: str, frames: int) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="tho-bench-") as tmp:
        out = Path(tmp) / "one.json"
        cmd = [sys.executable, "-m", "tho.bench", "speed", "--in-process", "--config", args.config,
               "--frames", str(frames), "--precision", precision, "--device", args.device, "--skip", args.skip,
               "--chunk", str(args.chunk), "--threads", str(args.threads), "--repeats", str(args.repeats),
               "--out", str(out)]
        if args.recipe:
            cmd += ["--recipe", args.recipe]
        if args.hop:
            cmd += ["--hop", str(args.hop)]
        proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_measure_env())
        if proc.returncode != 0:
            raise RuntimeError(f"benchmark subprocess failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")
        return json.loads(out.read_text())["runs"][0]


def run_speed(args: argparse.Namespace) -> int:
    import torch

    skip = _skips(args.skip)
    device = resolve_device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    if min(args.frames) < 1 or args.chunk < 1 or args.repeats < 1:
        raise SystemExit("tho bench: --frames, --chunk and --repeats must be >= 1")
    results = []
    for precision in args.precision:
        for frames in args.frames:
            if args.in_process:
                results.append(bench_once(args.config, args.recipe, precision, frames, device=device,
                                          chunk=args.chunk, hop=args.hop, skip=skip, repeats=args.repeats))
            else:
                results.append(_measure_in_subprocess(args, precision, frames))
    out = Path(args.out or f"runs/bench/speed_{args.config}.json")
    write_json(out, {"runs": results, "ratios": length_ratios(results)})
    print(format_table(results), end="")
    print(f"[tho] benchmark written to {out}")
    return 0


def run_streaming(args: argparse.Namespace) -> int:
    from omegaconf import OmegaConf

    from tho.config import from_container
    from tho.inference import full_lookahead, lookahead_errors
    from tho.system import THOSystem
    from tho.trainer import build_datamodule

    if not args.ckpt or not Path(args.ckpt).is_file():
        raise SystemExit(f"tho bench streaming: --ckpt must name a checkpoint file, got {args.ckpt!r}")
    system = THOSystem.load_from_checkpoint(args.ckpt, map_location="cpu").eval()
    net = system.net
    full = full_lookahead(net.temporal)
    lookaheads = args.lookaheads or sorted({0, full // 8, full // 4, full // 2, full})
    cfg = from_container(OmegaConf.to_container(system.cfg, resolve=True))
    dm = build_datamodule(cfg)
    dm.setup("test")

    def batches():
        for i, batch in enumerate(dm.test_dataloader()):
            if args.sequences and i >= args.sequences:
                return
            yield batch

    rows = lookahead_errors(net, batches(), lookaheads)
    keys = [k for k in rows[0] if k not in ("lookahead", "frames")]
    print(f"streaming lookahead study: {args.ckpt}, {rows[0]['frames']} test frames, full lookahead {full} frames")
    print(f"{'lookahead':>10}{'(s @30fps)':>11}" + "".join(f"{k:>28}" for k in keys))
    for r in rows:
        print(f"{r['lookahead']:>10}{r['lookahead'] / 30:>11.2f}" + "".join(f"{r[k]:>28.3f}" for k in keys))
    out = Path(args.out or "runs/bench/streaming.json")
    write_json(out, {"ckpt": str(args.ckpt), "full_lookahead": full, "rows": rows})
    print(f"[tho] streaming study written to {out}")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    """Run ``tho bench`` from parsed :func:`add_bench_args` options."""
    return run_streaming(args) if args.mode == "streaming" else run_speed(args)


def main_bench(argv: Optional[list[str]] = None) -> int:
    parser = add_bench_args(argparse.ArgumentParser(prog="tho bench", description=__doc__.split("\n\n")[0]))
    return run_bench(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main_bench())
