"""What the test figures would be if the object were perfect and the human were left at the prior:
the floor that a network which never corrects the human can reach (docs/results/benchmark.md).

Rows, each through the same metrics as ``tho test`` (the run's protocol and sample count):
- ``network``: the model as given (``untrained``: the prior human and the mean object start);
- ``prior + GT object``: the model's human, the ground-truth object pose (camera frame);
- ``prior + GT contact``: the model's human, the ground-truth object pose relative to the
  pelvis moved onto the predicted pelvis (the object exactly where the human's hands put it).

    python tools/analysis/floors.py RUN_DIR CKPT|untrained [--rows network,gt_object,gt_contact] [k=v ...]

e.g. ``data.human_prior.depth_m=0`` for the floor of a prior without its depth error.
"""

from __future__ import annotations

import sys

import torch

from _load import load

ROWS = {"network": "network", "gt_object": "prior + GT object", "gt_contact": "prior + GT contact"}
COLS = ("cd_h", "cd_o", "cd_c", "v2v", "acc_h", "acc_o")


def contact_pose(R: torch.Tensor, T: torch.Tensor, root_gt: torch.Tensor, pelvis_gt: torch.Tensor,
                 root_pred: torch.Tensor, pelvis_pred: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The object pose ``R [..., 3, 3], T [..., 3]`` moved from the ground-truth pelvis frame
    (``root_gt [..., 3, 3]``, ``pelvis_gt [..., 3]``) onto the predicted one, so that its pose
    relative to the pelvis is kept."""
    rel = root_pred @ root_gt.transpose(-1, -2)
    return rel @ R, (rel @ (T - pelvis_gt)[..., None])[..., 0] + pelvis_pred


def _object_override(batch: dict, out: dict, model, row: str) -> dict:
    if row == "network":
        return out
    R, T = batch["gt_obj_R"], batch["gt_obj_T"]  # [B, T, 3, 3], [B, T, 3]
    if row == "gt_contact":
        pred, gt = model.meshes(batch, out)
        R, T = contact_pose(R, T, batch["gt_global_orient"], gt["joints"][:, :, 0],
                            out["pred_global_orient"], pred["joints"][:, :, 0])
    return {**out, "pred_obj_R": R, "pred_obj_T": T}


def main(run: str, ckpt: str, *args: str) -> None:
    from tho.system import primary

    rows, overrides = list(ROWS), list(args)
    if "--rows" in overrides:
        i = overrides.index("--rows")
        rows = overrides[i + 1].split(",")
        del overrides[i : i + 2]
        if unknown := set(rows) - set(ROWS):
            raise SystemExit(f"--rows: unknown {sorted(unknown)}; choose from {list(ROWS)}")
    _, model, dm = load(run, ckpt, overrides)
    forward = model.forward
    table = {}
    for row in rows:
        model.forward = lambda batch, row=row: _object_override(batch, forward(batch), model, row)
        with torch.no_grad():
            for i, batch in enumerate(dm.test_dataloader()):
                model.test_step(batch, i)
        table[ROWS[row]] = primary(model.test_metrics.compute(), model.test_metrics)
        model.test_metrics.reset()
    print("| | " + " | ".join(COLS) + " |\n|---" + "|--:" * len(COLS) + "|")
    for row, v in table.items():
        print(f"| {row} | " + " | ".join(f"{v[c]:.3f}" if c.startswith("acc") else f"{v[c]:.2f}" for c in COLS) + " |")


if __name__ == "__main__":
    main(*sys.argv[1:])
