"""Your own footage without gt, end to end: clicked sequences (MOT folders with their gt
deleted, or plain video files) -> ``pstrack run`` / the README's "Your own video" block ->
pseudo boxes, a points-trained model, tracks of every frame of every sequence, exports; and
no step of such a run opens a gt file."""

from __future__ import annotations

import builtins
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
import yaml

from pstrack.cli import main
from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import generate_dataset
from pstrack.labels.points import points_path, synthesize_points, write_points

TINY = {"epochs": 1, "input_size": [96, 128], "batch_size": 4, "threads": 1,
        "model": {"head_channels": 16, "embed_dim": 8}}
FRAMES, CLICKED = 12, (1, 8)          # synth-001 clicked on frames 1-8; synth-002 never clicked


def own_footage(root: Path, videos: bool = False) -> tuple[Path, Path]:
    """``(DATA, CLICKS)``: two synthetic sequences with clicks (gt centres of frames 1-8 of
    the first one) and then no gt, no ``seqinfo.ini``: one folder of images per sequence, or
    (``videos``) one ``.mp4`` per sequence."""
    gen = root / "generated"
    generate_dataset(gen, num_seqs=2, num_frames=FRAMES, num_objects=3, width=128, height=96, seed=1)
    clicks = root / "clicks"
    seq = find_sequences(gen)[0]
    pts = synthesize_points(read_gt(seq), seq.width, seq.height, 0.0, np.random.default_rng(0))
    write_points(points_path(clicks, seq.name), pts.select((pts.frame >= CLICKED[0]) & (pts.frame <= CLICKED[1])))
    if videos:
        from pstrack.viz.video import FrameWriter

        data = root / "videos"
        data.mkdir()
        for s in find_sequences(gen):
            with FrameWriter(data / f"{s.name}.mp4", "mp4", fps=s.fps) as w:
                for k, img in s:
                    w.write(k, img)
        shutil.rmtree(gen)
        return data, clicks
    data = root / "images"
    data.mkdir()
    for s in find_sequences(gen):
        shutil.move(s.path / "img1", data / s.name)
    shutil.rmtree(gen)
    return data, clicks


def _keep_threads(fn):
    n = torch.get_num_threads()
    try:
        return fn()
    finally:
        torch.set_num_threads(n)


def test_a_run_without_gt_tracks_every_frame_and_never_opens_a_gt_file(tmp_path, capsys, monkeypatch):
    data, clicks = own_footage(tmp_path)
    work = tmp_path / "work"
    (tmp_path / "own.yaml").write_text(yaml.safe_dump({
        "work": str(work), "data": str(data), "points_dir": str(clicks), "train": TINY,
        "val_every": 1, "render": False, "progress": False, "export": ["cvat-video", "mot"]}))
    gt_reads, opened = [], []
    import pstrack.data.groundtruth as groundtruth

    real_read_gt, real_open = groundtruth.read_gt, io.open

    def spy_read_gt(seq, *a, **k):
        gt_reads.append(seq.name)
        return real_read_gt(seq, *a, **k)

    def spy_open(file, *a, **k):
        mode = a[0] if a else k.get("mode", "r")
        if isinstance(file, (str, os.PathLike)) and "r" in mode:     # reads (the MOT export writes gt/)
            opened.append(Path(file))
        return real_open(file, *a, **k)

    monkeypatch.setattr(groundtruth, "read_gt", spy_read_gt)
    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(io, "open", spy_open)
    assert _keep_threads(lambda: main(["run", "--config", str(tmp_path / "own.yaml")])) == 0
    monkeypatch.undo()
    out = capsys.readouterr()
    assert gt_reads == []
    # the run's own MOT export (work/export_points/mot/<seq>/gt/) is read back only to seal
    # the step's outputs by digest; nothing else named gt may be opened
    exported = work / "export_points"
    assert opened and not [p for p in opened if ("gt" in p.parts or p.name == "gt.txt")
                           and exported not in p.parents]
    # box mode needs boxes: skipped, said in one line; the points run trains on the clicked frames
    assert "[train_box] skipped: box supervision trains on gt boxes" in out.err + out.out
    steps = {p.stem for p in (work / "steps").glob("*.json")}
    assert steps == {"pseudo", "pseudo_picture", "train_points", "track_points", "export_points"}
    results = json.loads((work / "results.json").read_text())
    assert results["split"] == {"fit": "1-6", "val": "7-8", "score": None, "default": False}
    assert results["validation"]["points"]["frames"] == [7, 8]
    assert results["pseudo_quality"]["tfp"] is None
    scores = results["scores"]["points"]
    assert scores["combined"] is None and scores["sequences"] == {}
    assert scores["timing"]["frames"] == 2 * FRAMES                 # every frame of both, unclicked one too
    assert set(scores["counts"]) == {"synth-001", "synth-002"}
    for name, c in scores["counts"].items():
        rows = (work / "tracks_points" / f"{name}.txt").read_text().splitlines()
        assert c["boxes"] == len(rows) and c["tracks"] == len({r.split(",")[1] for r in rows})
        assert (work / "export_points" / "cvat-video" / f"{name}.xml").is_file()
        assert (work / "export_points" / "mot" / name / "gt" / "gt.txt").is_file()
    assert "Not scored (no gt): tracks and boxes per sequence" in out.out
    assert f"| points | synth-002 | {scores['counts']['synth-002']['tracks']} |" in out.out
    page = (work / "report.html").read_text()
    assert "Not scored (no gt)" in page and "synth-002" in page and "pseudo_picture" in page


def test_a_run_without_clicks_or_gt_stops_in_one_line(tmp_path, capsys):
    data, _ = own_footage(tmp_path)
    (tmp_path / "own.yaml").write_text(yaml.safe_dump({"work": str(tmp_path / "w"), "data": str(data),
                                                       "train": TINY, "progress": False}))
    assert main(["run", "--config", str(tmp_path / "own.yaml")]) == 2
    err = capsys.readouterr().err
    assert "no points_dir with clicks, and no gt to synthesise points from" in err and len(err.splitlines()) == 1


def test_demo_takes_your_clicks_and_the_machines_threads():
    from pstrack.commands.demo import demo_config

    cfg = demo_config(data="videos", points="clicks")
    assert cfg.points_dir == "clicks" and cfg.data == "videos"
    assert "threads" not in cfg.train                         # torch's default thread count
    assert demo_config(threads=1).train["threads"] == 1
    assert main(["demo", "--points", "clicks"]) == 2          # clicks without the footage


def readme_block() -> str:
    """The fenced bash block of the README's "Your own video" section."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("\n## Your own video\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the section holds one bash block"
    return blocks[0]


def test_the_readme_walkthrough_runs_on_video_files_without_gt(tmp_path):
    """The block as the README prints it, on a folder of plain .mp4 files (no seqinfo.ini,
    no gt) and clicks made beforehand; the one interactive line (``# interactive:``, the
    browser page) is left out: the clicks exist."""
    data, clicks = own_footage(tmp_path, videos=True)
    block = readme_block()
    lines = block.splitlines()
    interactive = [ln for ln in lines if "# interactive:" in ln]
    assert len(interactive) == 1 and "pstrack annotate" in interactive[0]
    script = "set -euo pipefail\n" + "\n".join(ln for ln in lines if ln not in interactive) + "\n"
    env = {**os.environ, "DATA": str(data), "CLICKS": str(clicks), "TRAIN": json.dumps(TINY),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    done = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    work = tmp_path / "own-work"
    for name in ("synth-001", "synth-002"):
        assert (work / "tracks_points" / f"{name}.txt").is_file()
        assert (work / "export_points" / "cvat-video" / f"{name}.xml").is_file()
    assert (work / "run_points" / "model.pt").is_file()
    results = json.loads((work / "results.json").read_text())
    assert results["scores"]["points"]["timing"]["frames"] == 2 * FRAMES
