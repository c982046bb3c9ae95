"""Training clips carry their prior and ground-truth meshes, posed in the loader
(tho.data.dataset, ``clip_meshes``): one training step gives the same loss and gradients as
when THONet and THOSystem pose them in the step (the path evaluation batches still take)."""

from __future__ import annotations

import torch

from conftest import DEMO, tiny_overrides
from tho.config import load_recipe
from tho.system import THOSystem
from tho.trainer import build_datamodule

LOADER_MESHES = ("prior_vertices", "prior_joints", "gt_verts_h", "gt_joints")


def _step(system: THOSystem, batch: dict) -> tuple[torch.Tensor, list[torch.Tensor]]:
    system.zero_grad(set_to_none=True)
    loss = system.training_step(batch, 0)
    loss.backward()
    return loss.detach(), [p.grad.clone() for p in system.net.parameters() if p.grad is not None]


def test_loader_meshes_leave_the_training_step_unchanged(tiny_world, one_thread):
    torch.manual_seed(0)
    cfg = load_recipe(DEMO, tiny_overrides(tiny_world))
    dm = build_datamodule(cfg)
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert set(LOADER_MESHES) <= set(batch), "training clips should carry their meshes"
    assert "gt_verts_h" not in dm.dataset("val")[0], "whole sequences are posed in the step"
    # a prior without a mesh of its own: every vertex array came from the loader's body model
    in_step = {k: v for k, v in batch.items() if k not in LOADER_MESHES}

    system = THOSystem(cfg).train()
    system.log = lambda *a, **k: None  # no Trainer
    with torch.no_grad():
        gt = system._gt_body(in_step)
        prior = system.net.prior_geometry(in_step)
    torch.testing.assert_close(batch["gt_verts_h"], gt[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(batch["gt_joints"], gt[1], rtol=0, atol=1e-6)
    torch.testing.assert_close(batch["prior_vertices"], prior["vertices"], rtol=0, atol=1e-6)
    torch.testing.assert_close(batch["prior_joints"], prior["joints"], rtol=0, atol=1e-6)

    loss_loader, grads_loader = _step(system, batch)
    loss_step, grads_step = _step(system, in_step)
    torch.testing.assert_close(loss_loader, loss_step, rtol=1e-6, atol=0)
    assert len(grads_loader) == len(grads_step) > 0
    for a, b in zip(grads_loader, grads_step):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-7)


def test_pose_in_loader_is_the_recipes_switch(tiny_world):
    """``data.pose_in_loader``: on in the CPU demo, off in the paper's GPU recipe, and off means
    training clips without loader meshes (posed in the step, as evaluation batches are)."""
    assert load_recipe(DEMO, tiny_overrides(tiny_world)).data.pose_in_loader is True
    assert load_recipe(DEMO.parent / "full.yaml", validate=False).data.pose_in_loader is False
    cfg = load_recipe(DEMO, [*tiny_overrides(tiny_world), "data.pose_in_loader=false"])
    dm = build_datamodule(cfg)
    dm.prepare_data()
    dm.setup("fit")
    item = dm.dataset("train")[(0, 0, 4)]
    assert not set(LOADER_MESHES) & set(item)
