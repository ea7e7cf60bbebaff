"""The tiny AR-MOT schedule's first steps (issue 37), as ``test_motip_schedule.py`` pins the
MOTIP arm's: with ``configs/armot_tiny.yaml``'s model, learning rate, warm-up, clipping and
parameter groups, the box baseline's loss falls, its ID loss goes well below chance
(``ln(K + 1)``, K slots and ``<new>``) and detections above the tracker's threshold appear on
its objects.

With the earlier tiny config (slot embeddings summed into the tokens over the whole LM
width, 2 slot labellings a clip) the ID loss was still at chance after these 60 steps and
this test failed (docs/results.md has the levers measured with this loop). Run as a script,
``python tests/test_armot_schedule.py '{"id_groups": 2}'`` prints the loop's losses with
those ArmotConfig fields changed (the lever runs)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers import first_quarter_losses
from test_motip import square_clips
from torchvision.ops import box_iou

from pstrack.model.armot import armot_param_groups, build_armot, load_armot_config

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "armot_tiny.yaml"
STEPS = 60


def first_steps(changes: dict | None = None, steps: int = STEPS, verbose: bool = False):
    """The tiny schedule's first ``steps`` box-mode steps on 2-object square clips (the YAML's
    config with ``changes``): ``(model in eval mode, per-step losses, clips, targets, cfg)``."""
    schedule = yaml.safe_load(TINY.read_text())
    cfg = dataclasses.replace(load_armot_config(TINY), **{
        "box_loss": "l1", "lambda_giou": 0.4, "use_pewa": False, "traj_occlusion_p": 0.0,
        "traj_switch_p": 0.0, **(changes or {})})
    torch.manual_seed(0)
    model = build_armot(cfg).train()
    lr = float(schedule["lr"])
    opt = torch.optim.AdamW(armot_param_groups(model, lr, float(schedule["backbone_lr_mult"]),
                                               float(schedule["weight_decay"])), lr=lr)
    clips, targets = square_clips(num_seqs=1, length=3, objects=2)
    for clip in targets:
        for t in clip:
            t["box_scores"] = torch.ones_like(t["box_scores"])

    def report(step, losses):
        if verbose and step % 10 == 9:
            print(f"step {step + 1}: loss_cls {losses[-1]['loss_cls']:.3f}, loss_id mean of the last 10 "
                  f"{np.mean([x['loss_id'] for x in losses[-10:]]):.3f}", flush=True)

    losses = first_quarter_losses(model, opt, schedule, clips, targets, steps, report)
    return model.eval(), losses, clips, targets, cfg


@pytest.mark.slow
@pytest.mark.usefixtures("one_torch_thread")
def test_tiny_schedule_first_steps_loss_falls_id_below_chance_and_detections_appear():
    model, losses, clips, targets, cfg = first_steps()
    first = np.mean([x["loss"] for x in losses[:3]])
    last = np.mean([x["loss"] for x in losses[-3:]])
    assert last < 0.6 * first, (first, last)
    assert np.mean([x["loss_cls"] for x in losses[-3:]]) < 0.5 * losses[0]["loss_cls"]
    chance = math.log(cfg.num_id_vocabulary + 1)
    last_id = [x["loss_id"] for x in losses[-10:]]
    assert np.mean(last_id) < 0.5 * chance, last_id

    dets = model(clips.flatten(0, 1))
    frames = [t for clip in targets for t in clip]
    found = 0
    for det, target in zip(dets, frames):
        keep = det["scores"] > cfg.det_thresh
        assert int(keep.sum()) >= 1, det["scores"][:5]
        found += int((box_iou(det["boxes"][keep], target["boxes"]).max(0).values > 0.3).sum())
    assert found >= len(frames)      # on average one object a frame found by a confident query


if __name__ == "__main__":
    torch.set_num_threads(1)
    first_steps(json.loads(sys.argv[1]) if len(sys.argv) > 1 else None, verbose=True)
