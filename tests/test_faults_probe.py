"""What bench/cli_probe.py found (issue 34): ``show`` writing into an input or another
command's folder and drawing boxes off the frame, ``refine`` fusing a pseudo box off the
frame, ``points`` clicking a gt box off the frame, a many-line error for a file that is no
state dict, and tracebacks for ``--ospa-cutoff nan`` and ``--lr nan``. Tiny synthetic data,
no training."""

from __future__ import annotations

import math

import pytest

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import generate_dataset
from pstrack.errors import PstrackError
from pstrack.labels.points import synthesize_points, write_points
from test_faults import cli, fails, snapshot

SEQ = "synth-001"


@pytest.fixture
def world(tmp_path):
    """Two 64x64 sequences of 4 frames, their points, and pseudo boxes (the gt boxes)."""
    generate_dataset(tmp_path / "data", num_seqs=2, num_frames=4, num_objects=2, width=64, height=64, seed=3)
    (tmp_path / "pseudo").mkdir()
    for s in find_sequences(tmp_path / "data"):
        gt = read_gt(s)
        write_points(tmp_path / "points" / f"{s.name}.txt", synthesize_points(gt, s.width, s.height))
        (tmp_path / "pseudo" / f"{s.name}.txt").write_text("".join(
            f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},0.9,0.9,0.9\n" for f, i, (x, y, w, h) in
            zip(gt.frame, gt.id, gt.xywh)))
    return tmp_path


def show(world, out, pseudo=None):
    return ["show", "pseudo", "--data", world / "data", "--pseudo", pseudo or world / "pseudo", "--points",
            world / "points", "--out", out]


def test_show_refuses_an_input_folder_or_another_commands_folder(world, capsys):
    for out, words in ((world / "pseudo", "pseudo folder"), (world / "data", "data folder"),
                       (world / "points", "points folder")):
        fails(capsys, show(world, out), out, words, unchanged=[world])
    tracks = world / "tracks"
    tracks.mkdir()
    (tracks / ".pstrack-folder.json").write_text('{"kind": "tracks", "written_by": "pstrack"}\n')
    fails(capsys, show(world, tracks), tracks, "tracks folder", unchanged=[world])
    assert cli(show(world, world / "pictures")) == 0
    pictures = sorted(p.name for p in (world / "pictures").iterdir() if not p.name.startswith("."))
    assert pictures == ["synth-001", "synth-002"]


@pytest.mark.parametrize("row,words", [("1,9,900,900,6,15,0.5,0.5,0.9", "wholly outside the 64x64 frame"),
                                       ("99,9,10,10,6,15,0.5,0.5,0.9", "frame 99")])
def test_show_refuses_a_pseudo_box_wrong_for_the_frame(world, capsys, row, words):
    path = world / "pseudo" / f"{SEQ}.txt"
    path.write_text(row + "\n" + path.read_text())
    fails(capsys, show(world, world / "pictures"), f"{path}:1", words, unchanged=[world])


def test_refine_refuses_a_pseudo_box_off_the_frame_before_fusing(world):
    from pstrack.train.refine import RefineConfig, refine_sequence

    path = world / "pseudo" / f"{SEQ}.txt"
    path.write_text("1,9,-80,10,20,20,0.5,0.5,0.9\n" + path.read_text())
    seq = next(s for s in find_sequences(world / "data") if s.name == SEQ)
    cfg = RefineConfig(run="unused", data=str(world / "data"), points=str(world / "points"),
                       pseudo=str(world / "pseudo"), out=str(world / "refined"))
    with pytest.raises(PstrackError, match="wholly outside") as err:
        refine_sequence(cfg, seq, model=None, input_size=(64, 64), device="cpu")   # refused before the model
    assert (err.value.path, err.value.line) == (path, 1)


def test_no_point_is_synthesised_for_a_gt_box_off_the_frame(world):
    seq = next(s for s in find_sequences(world / "data") if s.name == SEQ)
    gt = read_gt(seq)
    gt.xywh[0] = (900, 900, 8, 16)                 # wholly off the 64x64 frame
    gt.xywh[1, :2] = (-6, 20)                      # partly off: still clicked, inside the frame
    pts = synthesize_points(gt, 64, 64)
    rows = set(zip(pts.frame.tolist(), pts.id.tolist()))
    assert (int(gt.frame[0]), int(gt.id[0])) not in rows
    assert (int(gt.frame[1]), int(gt.id[1])) in rows
    assert len(pts) == len(gt) - 1 and pts.xy.min() >= 0


def test_a_file_that_is_no_state_dict_gives_one_line(tmp_path):
    from pstrack.model.backbone import read_state_dict

    path = tmp_path / "weights.pt"
    path.write_text("1,1,10,10,20,20,0.9,-1,-1,-1\n")
    with pytest.raises(PstrackError) as err:
        read_state_dict(path)
    assert len(str(err.value).splitlines()) == 1 and str(path) in str(err.value)


def test_ospa_cutoff_nan_is_refused_in_one_line(world, capsys):
    tracks = world / "tracks"
    tracks.mkdir()
    for s in find_sequences(world / "data"):
        (tracks / f"{s.name}.txt").write_text("1,1,10,10,20,20,0.9,-1,-1,-1\n")
    for value in ("nan", "inf", "0"):
        fails(capsys, ["eval", "--data", world / "data", "--tracks", tracks, "--ospa-cutoff", value],
              "OSPA needs cutoff > 0", unchanged=[world])
    before = snapshot(world)
    assert cli(["eval", "--data", world / "data", "--tracks", tracks, "--ospa-order", "2"]) == 0
    assert snapshot(world) == before


@pytest.mark.parametrize("lr", [math.nan, math.inf, 0.0])
def test_a_learning_rate_that_is_not_a_finite_positive_number_is_refused(lr):
    from pstrack.train.config import TrainConfig

    with pytest.raises(PstrackError, match="lr must be a finite number > 0"):
        TrainConfig(lr=lr)
    assert TrainConfig(lr=0.01).lr == 0.01


def test_pseudo_refuses_a_nan_neighbour_distance(world, capsys):
    out = world / "boxes"
    fails(capsys, ["pseudo", "--data", world / "data", "--points", world / "points", "--out", out,
                   "--tau-dist", "nan", "--quiet"], "tau_dist must be >= 0", unchanged=[world])
    assert not out.exists()
