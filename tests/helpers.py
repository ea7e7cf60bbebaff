"""Small builders shared by the tests: tiny MOTChallenge sequences written to a tmp folder."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def write_seqinfo(folder: Path, name: str, length: int, width: int, height: int,
                  fps: float = 10, im_ext: str = ".jpg", drop: str | None = None) -> Path:
    keys = {"name": name, "imDir": "img1", "frameRate": fps, "seqLength": length,
            "imWidth": width, "imHeight": height, "imExt": im_ext}
    if drop:
        keys.pop(drop)
    text = "[Sequence]\n" + "".join(f"{k}={v}\n" for k, v in keys.items())
    path = folder / "seqinfo.ini"
    path.write_text(text)
    return path


def make_sequence(root: Path, name: str = "seq01", frames: int = 5, width: int = 64, height: int = 48,
                  pad: int = 6, ext: str = ".jpg", gt_rows: list[str] | None = None,
                  video: bool = False) -> Path:
    """A tiny sequence: gradient frames with a bright square (id 1) moving right."""
    folder = root / name
    (folder / "gt").mkdir(parents=True)
    imgs = []
    for k in range(1, frames + 1):
        img = np.zeros((height, width, 3), np.uint8)
        img[..., 0] = np.linspace(0, 255, width, dtype=np.uint8)[None, :]
        img[10:20, 5 + k:15 + k] = 255
        imgs.append(img)
    if video:
        writer = cv2.VideoWriter(str(folder / f"{name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10,
                                 (width, height))
        for img in imgs:
            writer.write(img)
        writer.release()
    else:
        (folder / "img1").mkdir()
        for k, img in enumerate(imgs, start=1):
            cv2.imwrite(str(folder / "img1" / f"{k:0{pad}d}{ext}"), img)
    write_seqinfo(folder, name, frames, width, height, im_ext=ext)
    if gt_rows is None:
        gt_rows = [f"{k},1,{5 + k},10,10,10,1,1,1" for k in range(1, frames + 1)]
    (folder / "gt" / "gt.txt").write_text("\n".join(gt_rows) + "\n")
    return folder


def forbid_gt(monkeypatch) -> None:
    """Make every read of ground truth fail (the gt reader and the one label builder that
    imports it), for tests that a points-mode step never reads gt."""
    def refuse(*a, **k):
        raise AssertionError("a gt file was read in points mode")
    monkeypatch.setattr("pstrack.data.groundtruth.read_gt", refuse)
    monkeypatch.setattr("pstrack.labels.box_targets.read_gt", refuse)


BENCH = Path(__file__).resolve().parents[1] / "bench"


def load_bench(name: str):
    """``bench/<name>.py`` as a module, registered in ``sys.modules`` (dataclasses look their
    module up there)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run_bench(module, argv) -> int:
    """``module.main(argv)`` with torch's thread count restored afterwards (benches set theirs)."""
    import torch

    n = torch.get_num_threads()
    try:
        return module.main(argv)
    finally:
        torch.set_num_threads(n)


def walker_missed(frames: int = 30, missed: tuple[int, int] = (14, 16)):
    """One walker (30 x 80 px, moving 3 px a frame right) on frames ``1..frames``, its
    detection (score 0.9) missing on frames ``missed`` (inclusive): returns ``(detections,
    reference)``, frame -> ``{'boxes' xyxy px, 'scores', 'embeddings'}`` and a
    :class:`~pstrack.data.motio.MotTable` of the walker on every frame (xywh px)."""
    from pstrack.data.motio import MotTable

    dets, rows = {}, []
    for k in range(1, frames + 1):
        box = np.array([[10 + 3 * k, 10, 40 + 3 * k, 90]], np.float32)
        rows.append((k, 1, box[0, 0], 10, 30, 80))
        gone = missed[0] <= k <= missed[1]
        dets[k] = {"boxes": box[:0] if gone else box, "scores": np.full(0 if gone else 1, 0.9, np.float32),
                   "embeddings": None}
    a = np.asarray(rows, np.float64)
    ref = MotTable(a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:6].astype(np.float32),
                   np.ones(len(a), np.float32), np.zeros((len(a), 0)), np.arange(len(a)))
    return dets, ref


def first_quarter_losses(model, opt, schedule: dict, clips, targets, steps: int, on_step=None) -> list[dict]:
    """Train a query arm for ``steps`` steps on ``clips`` / ``targets`` under the first quarter
    of a tiny YAML ``schedule`` (warm-up done, no learning-rate drop yet), clipping gradients
    at its ``grad_clip``; the per-step losses as floats. ``on_step(step, losses)`` runs after
    each step (for printing)."""
    import torch

    from pstrack.train.loop import lr_factor

    total = 4 * steps
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, total, float(schedule["warmup"]), tuple(schedule["lr_drops"]),
                                 float(schedule["lr_gamma"]), "step"))
    losses = []
    for step in range(steps):
        out = model(clips, targets)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), float(schedule["grad_clip"]))
        opt.step()
        sched.step()
        losses.append({k: float(v.detach()) for k, v in out.items()})
        if on_step is not None:
            on_step(step, losses)
    return losses


def firing_dense_run(run: Path) -> Path:
    """An untrained tiny dense-detector run folder (64x64 input) whose heat-map fires
    everywhere, so that ``pstrack track`` writes tracks: for tests of what the tracking
    commands write, not of what they find."""
    import torch

    from pstrack.config import save_config
    from pstrack.model.detector import PointDetector
    from pstrack.train import TrainConfig

    torch.manual_seed(0)
    cfg = TrainConfig(input_size=(64, 64), model={"head_channels": 8, "embed_dim": 4, "score_threshold": 0.0})
    run.mkdir(parents=True)
    save_config(cfg, run / "config.yaml")
    model = PointDetector(cfg.detector_config())
    with torch.no_grad():
        model.heads.heatmap[-1].bias.fill_(6.0)
    torch.save(model.state_dict(), run / "model.pt")
    return run
