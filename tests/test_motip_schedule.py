"""The tiny MOTIP schedule's first steps (issue 20): with ``configs/motip_tiny.yaml``'s
learning rate, warm-up, clipping and parameter groups, the box baseline's loss falls and
detections above the tracker's threshold appear on its objects within 60 steps.

Before the box baseline's L1 was Deformable DETR's (image-normalised), its regression term
drowned the classification: its scores stayed under the thresholds and it never started a
track (with the old L1 this test failed: best score 0.29 after 60 steps, on its earlier copy
of the squares; it now uses test_motip's). Points mode runs the
same loop (``mode`` parameter); it is left out to keep the suite's time."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers import first_quarter_losses
from test_motip import square_clips
from torchvision.ops import box_iou

from pstrack.model.motip import build_motip, load_motip_config, motip_param_groups

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "motip_tiny.yaml"
STEPS = 60

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["box"])     # points mode: the same loop (kept out for time)
def test_tiny_schedule_first_steps_loss_falls_and_detections_appear(mode):
    schedule = yaml.safe_load(TINY.read_text())
    cfg = load_motip_config(TINY)
    cfg = dataclasses.replace(
        cfg, box_loss="ugl" if mode == "points" else "l1", lambda_giou=0.0 if mode == "points" else 0.4,
        use_pewa=mode == "points", id_groups=1, traj_occlusion_p=0.0, traj_switch_p=0.0)
    torch.manual_seed(0)
    model = build_motip(cfg).train()
    lr = float(schedule["lr"])
    opt = torch.optim.AdamW(motip_param_groups(model, lr, float(schedule["backbone_lr_mult"]),
                                               float(schedule["weight_decay"])), lr=lr)
    clips, targets = square_clips(num_seqs=1, length=3, objects=2)
    if mode == "box":
        for clip in targets:
            for t in clip:
                t["box_scores"] = torch.ones_like(t["box_scores"])
    losses = first_quarter_losses(model, opt, schedule, clips, targets, STEPS)
    first = np.mean([x["loss"] for x in losses[:3]])
    last = np.mean([x["loss"] for x in losses[-3:]])
    assert last < 0.6 * first, (mode, first, last)
    assert np.mean([x["loss_cls"] for x in losses[-3:]]) < 0.5 * losses[0]["loss_cls"]

    model.eval()
    dets = model(clips.flatten(0, 1))
    frames = [t for clip in targets for t in clip]
    found = 0
    for det, target in zip(dets, frames):
        keep = det["scores"] > cfg.det_thresh
        assert int(keep.sum()) >= 1, (mode, det["scores"][:5])
        found += int((box_iou(det["boxes"][keep], target["boxes"]).max(0).values > 0.3).sum())
    assert found >= len(frames)      # on average one object a frame found by a confident query
