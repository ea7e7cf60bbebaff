"""The tracker runner: a model's detections mapped back to frame pixels, linked by BYTE,
written in the MOT format, rendered, and the `pstrack track` command."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from helpers import make_sequence

from pstrack.cli import main
from pstrack.config import save_config
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import read_mot
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.eval.metrics import evaluate_sequence
from pstrack.model.inference import DenseInference
from pstrack.model.transform import boxes_to_input, letterbox_params
from pstrack.track.dataset import DETECTOR_BYTE_DEFAULTS, make_association
from pstrack.track.sequence import track_sequence

INPUT = (96, 128)


class OracleModel(torch.nn.Module):
    """Stands in for the detector: returns the gt boxes of the frame it is shown, mapped
    into input pixels (so that the runner's mapping back to frame pixels is tested)."""

    def __init__(self, seq, order):
        super().__init__()
        self.gt = read_gt(seq)
        self.order = list(order)
        self.scale, self.pad, _ = letterbox_params(seq.width, seq.height, INPUT)

    def forward(self, images):
        out = []
        for _ in range(images.shape[0]):
            k = self.order.pop(0)
            rows = self.gt.select(self.gt.frame == k)
            boxes = boxes_to_input(rows.xyxy, self.scale, self.pad)
            n = len(rows)
            out.append({"boxes": torch.as_tensor(boxes), "scores": torch.full((n,), 0.9),
                        "embeddings": torch.zeros(n, 4)})
        return out


def test_detections_come_back_in_frame_pixels(tmp_path):
    seq = open_sequence(make_sequence(tmp_path, frames=3, width=64, height=48))
    model = OracleModel(seq, [2])
    (det,) = DenseInference(model, INPUT).detect_frames([seq.frame(2)])
    gt = read_gt(seq).select(read_gt(seq).frame == 2)
    assert np.allclose(det["boxes"], gt.xyxy, atol=1e-3)
    assert det["embeddings"].shape == (1, 4)


def test_oracle_detections_track_perfectly(tmp_path):
    from pstrack.data.synthetic import generate_dataset

    generate_dataset(tmp_path / "d", num_seqs=1, num_frames=30, num_objects=3, width=128, height=96, seed=2)
    (seq,) = find_sequences(tmp_path / "d")
    res = track_sequence(DenseInference(OracleModel(seq, seq.frame_numbers), INPUT),
                         make_association("byte", seq.fps), seq, batch_size=4)
    res.write(tmp_path / "out" / f"{seq.name}.txt")
    pred = read_mot(tmp_path / "out" / f"{seq.name}.txt")
    assert pred.xywh.shape[1] == 4 and set(np.unique(pred.frame)) <= set(seq.frame_numbers)
    m = evaluate_sequence(read_gt(seq), pred)
    assert m["MOTA"] > 0.9 and m["IDSW"] == 0 and m["HOTA"] > 0.8
    assert res.frames == 30 and res.detector_seconds > 0 and res.association_seconds > 0


def test_frame_range(tmp_path):
    seq = open_sequence(make_sequence(tmp_path, frames=6, width=64, height=48))
    res = track_sequence(DenseInference(OracleModel(seq, [3, 4, 5]), INPUT), make_association("byte", seq.fps),
                         seq, frames=(3, 5))
    assert res.frames == 3 and set(res.frame.tolist()) <= {3, 4, 5}


@pytest.fixture
def run_dir(tmp_path):
    """A run folder as the trainer leaves it, with a tiny randomly initialised detector."""
    from pstrack.model.detector import PointDetector
    from pstrack.train import TrainConfig

    torch.manual_seed(0)
    cfg = TrainConfig(input_size=INPUT, model={"head_channels": 16, "embed_dim": 8, "score_threshold": 0.0})
    run = tmp_path / "run"
    run.mkdir()
    save_config(cfg, run / "config.yaml")
    model = PointDetector(cfg.detector_config())
    with torch.no_grad():          # confident everywhere, so that BYTE keeps tracks to check
        model.heads.heatmap[-1].bias.fill_(6.0)
    torch.save(model.state_dict(), run / "model.pt")
    return run


def test_track_dataset_smooths_each_sequence_at_its_frame_rate(tmp_path, run_dir, monkeypatch):
    from pstrack.data.sequence import open_sequence
    from pstrack.track.dataset import track_dataset
    from pstrack.track.sequence import TrackResult

    widths = []
    smooth = TrackResult.with_boxes_smoothed
    monkeypatch.setattr(TrackResult, "with_boxes_smoothed", lambda self, s: widths.append(s) or smooth(self, s))
    data = make_sequence(tmp_path / "data", frames=4, width=64, height=48)
    plain = track_dataset(run_dir, data, tmp_path / "plain", "cpu", progress=False)["seq01"]
    got = track_dataset(run_dir, data, tmp_path / "out", "cpu", smooth_seconds=0.5, progress=False)["seq01"]
    assert widths == [0.0, pytest.approx(0.5 * open_sequence(data).fps)]
    assert got.frame.tolist() == plain.frame.tolist() and got.ids.tolist() == plain.ids.tolist()
    assert len(got.frame) and not np.allclose(got.xyxy, plain.xyxy)


def test_track_command_writes_mot_and_video(tmp_path, run_dir, capsys):
    data = make_sequence(tmp_path / "data", frames=4, width=64, height=48)
    out = tmp_path / "tracks"
    assert main(["track", "--run", str(run_dir), "--data", str(data), "--out", str(out), "--render",
                 "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    assert "detector" in printed and "association" in printed and "fps" in printed
    text = (out / "seq01.txt").read_text()
    assert text.splitlines(), "the detector (score threshold 0) should give tracks to check"
    for line in text.splitlines():
        assert line.endswith(",-1,-1,-1") and len(line.split(",")) == 10
    cap = cv2.VideoCapture(str(out / "seq01.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    cap.release()


def test_track_a_bare_video(tmp_path, run_dir):
    folder = make_sequence(tmp_path / "v", frames=5, width=64, height=48, video=True)
    assert main(["track", "--run", str(run_dir), "--data", str(folder / "seq01.avi"),
                 "--out", str(tmp_path / "t"), "--device", "cpu"]) == 0
    assert (tmp_path / "t" / "seq01.txt").is_file()


def test_track_weights_flag_tracks_with_the_given_state_dict(tmp_path, run_dir, capsys):
    data = make_sequence(tmp_path / "data", frames=3, width=64, height=48)
    silent = torch.load(run_dir / "model.pt")
    silent["heads.heatmap.2.bias"] = torch.full_like(silent["heads.heatmap.2.bias"], -20.0)
    torch.save(silent, run_dir / "val_best.pt")           # a chosen checkpoint that detects nothing
    args = ["track", "--run", str(run_dir), "--data", str(data), "--device", "cpu"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "seq01.txt").read_text().strip()          # model.pt: tracks
    assert main(args + ["--out", str(tmp_path / "b"), "--weights", str(run_dir / "val_best.pt")]) == 0
    assert (tmp_path / "b" / "seq01.txt").read_text().strip() == ""   # the given weights were used
    assert main(args + ["--out", str(tmp_path / "c"), "--weights", str(run_dir / "nope.pt")]) == 2
    assert "nope.pt" in capsys.readouterr().err


def test_track_rejects_a_folder_that_is_no_run(tmp_path, capsys):
    data = make_sequence(tmp_path / "data", frames=2)
    assert main(["track", "--run", str(tmp_path), "--data", str(data), "--out", str(tmp_path / "o")]) == 2
    assert "not a training run" in capsys.readouterr().err


def test_optimized_detector_gives_the_models_detections():
    from pstrack.model.detector import DetectorConfig, PointDetector

    torch.manual_seed(0)
    model = PointDetector(DetectorConfig(head_channels=16, embed_dim=8, score_threshold=0.0,
                                         max_detections=20)).eval()
    fast = DenseInference(model, INPUT, "cpu", batch_size=2)
    assert fast.optimized
    images = torch.rand(3, 3, *INPUT)              # another batch size than traced with
    with torch.no_grad():
        want, got = model(images), fast(images)
    for w, g in zip(want, got):
        assert torch.allclose(w["scores"], g["scores"], atol=1e-4)
        assert torch.allclose(w["boxes"], g["boxes"], atol=1e-2)
    assert not DenseInference(model, INPUT, "cpu", optimize=False).optimized


class LopsidedDetector(torch.nn.Module):
    """A dense detector stand-in: its heat-map peaks where the image is bright (one cell per
    4 x 4 pixels) and every cell predicts side distances l, t, r, b = 2, 3, 6, 5 px, so a
    mirrored image predicts 6 to the left and 2 to the right of the same person."""

    def forward_dense(self, images):
        heat = 20 * torch.nn.functional.avg_pool2d(images.mean(1, keepdim=True), 4) - 10
        b, _, h, w = heat.shape
        ltrb = torch.tensor([2.0, 3.0, 6.0, 5.0]).view(1, 4, 1, 1).expand(b, 4, h, w)
        return {"heatmap": heat, "ltrb": ltrb, "embedding": torch.ones(b, 2, h, w)}

    def decode(self, out, image_size):
        from pstrack.model.decode import decode_detections

        return decode_detections(out["heatmap"], out["ltrb"], out["embedding"], 4, image_size, 5, 0.5)

    def forward(self, images):
        return self.decode(self.forward_dense(images), tuple(images.shape[-2:]))


def test_flip_test_fuses_the_mirror_images_outputs():
    images = torch.zeros(1, 3, *INPUT)
    images[..., 40:44, 20:24] = 1.0                  # one bright cell: row 10, column 5
    plain = DenseInference(LopsidedDetector(), INPUT, optimize=False)(images)[0]
    flipped = DenseInference(LopsidedDetector(), INPUT, optimize=False, flip_test=True)(images)[0]
    centre = (5.5 * 4, 10.5 * 4)
    assert plain["boxes"].tolist() == [[centre[0] - 2, centre[1] - 3, centre[0] + 6, centre[1] + 5]]
    # the same peak, its score the mean of two equal probabilities; left and right averaged
    assert torch.allclose(flipped["scores"], plain["scores"])
    assert flipped["boxes"].tolist() == [[centre[0] - 4, centre[1] - 3, centre[0] + 4, centre[1] + 5]]
    assert torch.allclose(flipped["embeddings"], plain["embeddings"])


def test_flip_test_is_the_same_traced_or_eager_and_needs_a_dense_model():
    from pstrack.errors import PstrackError
    from pstrack.model.detector import DetectorConfig, PointDetector

    torch.manual_seed(0)
    model = PointDetector(DetectorConfig(head_channels=16, embed_dim=8, score_threshold=0.0,
                                         max_detections=20)).eval()
    images = torch.rand(2, 3, *INPUT)
    traced = DenseInference(model, INPUT, "cpu", batch_size=2, flip_test=True)
    assert traced.optimized
    for w, g in zip(DenseInference(model, INPUT, "cpu", optimize=False, flip_test=True)(images), traced(images)):
        assert torch.allclose(w["scores"], g["scores"], atol=1e-4)
        assert torch.allclose(w["boxes"], g["boxes"], atol=1e-2)
    with pytest.raises(PstrackError, match="flip test needs a dense detector"):
        DenseInference(torch.nn.Identity(), INPUT, flip_test=True)


@pytest.mark.parametrize("variant", [{"optimize": False}, {}, {"bf16": True}, {"flip_test": True}])
def test_skipping_the_embedding_head_keeps_boxes_and_scores(variant):
    from pstrack.model.detector import DetectorConfig, PointDetector

    torch.manual_seed(0)
    model = PointDetector(DetectorConfig(head_channels=16, embed_dim=8, score_threshold=0.0,
                                         max_detections=20)).eval()
    images = torch.rand(2, 3, *INPUT)
    with_emb = DenseInference(model, INPUT, "cpu", batch_size=2, **variant)
    without = DenseInference(model, INPUT, "cpu", batch_size=2, embeddings=False, **variant)
    assert with_emb.optimized == without.optimized == variant.get("optimize", True)
    calls = []
    hook = model.heads.embedding.register_forward_hook(lambda *a: calls.append(1))
    try:
        got = without(images)
        assert calls == []            # eager: the head is not run (a traced graph calls no hooks)
        want = with_emb(images)
    finally:
        hook.remove()
    for w, g in zip(want, got):
        assert torch.equal(w["scores"], g["scores"]) and torch.equal(w["boxes"], g["boxes"])
        assert w["embeddings"].shape == (len(w["scores"]), 8) and g["embeddings"] is None


def test_embeddings_without_an_embedding_head_are_dropped_too(tmp_path):
    seq = open_sequence(make_sequence(tmp_path, frames=3, width=64, height=48))
    (det,) = DenseInference(OracleModel(seq, [2]), INPUT, embeddings=False).detect_frames([seq.frame(2)])
    assert det["embeddings"] is None and len(det["boxes"]) == 1
    plain = LopsidedDetector()
    images = torch.zeros(1, 3, *INPUT)
    images[..., 40:44, 20:24] = 1.0
    (a,) = DenseInference(plain, INPUT, optimize=False)(images)
    (b,) = DenseInference(plain, INPUT, optimize=False, embeddings=False)(images)
    assert torch.equal(a["boxes"], b["boxes"]) and b["embeddings"] is None


def test_tracking_runs_the_embedding_head_only_for_an_appearance_association(tmp_path, run_dir, monkeypatch):
    import pstrack.track.dataset as tracking
    from pstrack.track.dataset import uses_appearance

    assert not uses_appearance("byte", None, False)
    assert uses_appearance("byte", None, True)
    assert uses_appearance("byte", {"embedding_weight": 0.3}, False)
    assert not uses_appearance("byte", {"embedding_weight": 0.0}, False)
    assert not uses_appearance("sort", None, False)
    made = []
    real = tracking.DenseInference

    def spy(*args, **kwargs):
        made.append(kwargs["embeddings"])
        return real(*args, **kwargs)

    monkeypatch.setattr(tracking, "DenseInference", spy)
    data = make_sequence(tmp_path / "data", frames=3, width=64, height=48)
    plain = tracking.track_dataset(run_dir, data, tmp_path / "a", device="cpu", progress=False,
                                   keep_detections=True)["seq01"]
    appearance = tracking.track_dataset(run_dir, data, tmp_path / "b", device="cpu", progress=False,
                                        keep_detections=True, use_embeddings=True)["seq01"]
    assert made == [False, True]
    assert all(d["embeddings"] is None for d in plain.detections.values())
    assert all(d["embeddings"] is not None for d in appearance.detections.values())
    for k, d in plain.detections.items():
        assert np.array_equal(d["boxes"], appearance.detections[k]["boxes"])


def test_box_nms_drops_the_lower_of_two_peaks_on_one_object():
    from pstrack.errors import PstrackError
    from pstrack.model.decode import check_nms_iou, suppress_overlaps

    # two cells two apart (8 px) on one 8 x 8 px box: IoU (6 x 8) / (2 * 64 - 48) = 0.6
    boxes = torch.tensor([[20.0, 40.0, 28.0, 48.0], [22.0, 40.0, 30.0, 48.0], [60.0, 10.0, 70.0, 30.0]])
    scores = torch.tensor([0.9, 0.7, 0.4])
    assert suppress_overlaps(boxes, scores, 0.5).tolist() == [0, 2]
    assert suppress_overlaps(boxes, scores, 0.7).tolist() == [0, 1, 2]     # IoU 0.6 is kept at 0.7
    assert suppress_overlaps(boxes, torch.tensor([0.5, 0.7, 0.4]), 0.5).tolist() == [1, 2]
    for bad in (1.0, -0.1, "0.5", True):
        with pytest.raises(ValueError, match=r"NMS IoU must be a number in \[0, 1\)"):
            check_nms_iou(bad)
    # in a detector: two bright cells two apart (8 px), whose boxes (32 x 8 px around each
    # cell) overlap by IoU 24 / 40 = 0.6; a third far away

    class WideBoxes(LopsidedDetector):
        def forward_dense(self, images):
            out = super().forward_dense(images)
            out["ltrb"] = torch.tensor([16.0, 3.0, 16.0, 5.0]).view(1, 4, 1, 1).expand_as(out["ltrb"])
            return out

    images = torch.zeros(1, 3, *INPUT)
    images[..., 40:44, 20:24] = 1.0
    images[..., 40:44, 28:32] = 0.9
    images[..., 8:12, 48:52] = 1.0
    plain = DenseInference(WideBoxes(), INPUT, optimize=False)(images)[0]
    kept = DenseInference(WideBoxes(), INPUT, optimize=False, nms_iou=0.5)(images)[0]
    assert len(plain["boxes"]) == 3 and len(kept["boxes"]) == 2
    assert kept["scores"].tolist() == plain["scores"][[0, 1]].tolist()     # the weaker neighbour goes
    assert len(kept["embeddings"]) == 2
    assert len(DenseInference(WideBoxes(), INPUT, optimize=False, nms_iou=0.7)(images)[0]["boxes"]) == 3
    with pytest.raises(PstrackError, match="NMS IoU must be"):
        DenseInference(WideBoxes(), INPUT, optimize=False, nms_iou=1.5)


def test_track_dataset_uses_the_default_byte_thresholds(tmp_path, run_dir, monkeypatch):
    import pstrack.track.dataset as tracking

    made = []
    real = tracking.make_association

    def spy(name="byte", frame_rate=30.0, **params):
        tracker = real(name, frame_rate, **params)
        made.append(tracker)
        return tracker

    monkeypatch.setattr(tracking, "make_association", spy)
    data = make_sequence(tmp_path / "data", frames=3, width=64, height=48)
    tracking.track_dataset(run_dir, data, tmp_path / "tracks", device="cpu", progress=False)
    assert len(made) == 1
    assert made[0].high_score_threshold == DETECTOR_BYTE_DEFAULTS["high_score_threshold"]
    assert made[0].new_track_threshold == DETECTOR_BYTE_DEFAULTS["new_track_threshold"]


def test_track_command_bf16_writes_the_same_format(tmp_path, run_dir, capsys):
    data = make_sequence(tmp_path / "data", frames=4, width=64, height=48)
    out = tmp_path / "tracks"
    assert main(["track", "--run", str(run_dir), "--data", str(data), "--out", str(out),
                 "--precision", "bf16", "--device", "cpu"]) == 0
    rows = (out / "seq01.txt").read_text().splitlines()
    assert rows and all(r.endswith(",-1,-1,-1") and len(r.split(",")) == 10 for r in rows)
    assert "detector (bf16)" in capsys.readouterr().out


@pytest.mark.parametrize("has_units", [True, False])
def test_precision_auto_is_bf16_only_on_a_cpu_with_bf16_units(monkeypatch, run_dir, has_units):
    import pstrack.track.dataset as tracking
    from pstrack import devices
    from pstrack.errors import PstrackWarning
    from pstrack.runs import load_model

    monkeypatch.setattr(devices, "cpu_has_bf16_units", lambda: has_units)
    assert devices.inference_bf16("auto", "cpu") is has_units
    assert devices.inference_bf16("auto", "cuda") is False          # CUDA: float32 (no CPU bf16 path)
    assert devices.inference_bf16("fp32", "cpu") is False
    if has_units:
        assert devices.inference_bf16("bf16", "cpu") is True
    else:                                            # forced where it is emulated: said so, once
        import warnings

        devices._warn_emulated_bf16.cache_clear()
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            assert [devices.inference_bf16("bf16", "cpu") for _ in range(2)] == [True, True]
        emulated = [w for w in said if issubclass(w.category, PstrackWarning)
                    and "without bf16 units" in str(w.message)]
        assert len(emulated) == 1
    model, cfg = load_model(run_dir, device="cpu")
    assert tracking.run_detector(model, cfg, "cpu").bf16 is has_units   # the default is auto
    assert tracking.run_detector(model, cfg, "cpu", precision="fp32").bf16 is False


def test_bad_precisions_are_refused():
    from pstrack import devices
    from pstrack.errors import PstrackError

    with pytest.raises(PstrackError, match="precision must be one of auto, bf16, fp32, got 'half'"):
        devices.inference_bf16("half", "cpu")
    with pytest.raises(PstrackError, match="precision bf16 is the CPU's bf16 path"):
        devices.inference_bf16("bf16", "cuda")


def test_track_command_flip_test(tmp_path, run_dir, capsys):
    data = make_sequence(tmp_path / "data", frames=4, width=64, height=48)
    out = tmp_path / "tracks"
    assert main(["track", "--run", str(run_dir), "--data", str(data), "--out", str(out), "--flip-test",
                 "--device", "cpu"]) == 0
    assert (out / "seq01.txt").is_file()
    assert main(["track", "--run", str(run_dir), "--data", str(data), "--out", str(tmp_path / "nms"),
                 "--nms-iou", "0.5", "--device", "cpu"]) == 0
    assert (tmp_path / "nms" / "seq01.txt").is_file()
    with pytest.raises(SystemExit):
        main(["track", "--run", str(run_dir), "--data", str(data), "--out", str(out), "--nms-iou", "1"])
    assert "NMS IoU must be a number in [0, 1)" in capsys.readouterr().err


def test_a_traced_detector_leaves_no_graph_in_torchs_process_wide_compilation_unit():
    """torch keeps traced / frozen graphs (frozen weights inside) in one process-wide unit
    forever unless told otherwise: a DenseInference per validation or sequence would add
    ~60 MB each to the process."""
    import torch.jit._state as jit_state

    from pstrack.model.detector import DetectorConfig, PointDetector

    model = PointDetector(DetectorConfig(head_channels=16, embed_dim=8)).eval()
    images = torch.rand(2, 3, *INPUT)
    before = len(jit_state._python_cu.get_functions())
    first = DenseInference(model, INPUT, "cpu", batch_size=2)
    second = DenseInference(model, INPUT, "cpu", batch_size=2, bf16=True)
    assert first.optimized and second.optimized
    assert len(jit_state._python_cu.get_functions()) == before
    eager = DenseInference(model, INPUT, "cpu", optimize=False)(images)
    del second
    for w, g in zip(eager, first(images)):            # the first still runs with the second gone
        assert torch.allclose(w["scores"], g["scores"], atol=1e-4)


def test_one_validation_traces_the_detector_once_for_all_its_sequences(tmp_path, monkeypatch):
    from pstrack.eval import validation
    from pstrack.model import inference
    from pstrack.model.detector import DetectorConfig, PointDetector

    made = []

    class Counted(inference.DenseInference):
        def __init__(self, *a, **k):
            made.append(1)
            super().__init__(*a, **k)

    monkeypatch.setattr(inference, "DenseInference", Counted)
    seqs = [open_sequence(make_sequence(tmp_path, name, frames=4)) for name in ("seqa", "seqb")]
    model = PointDetector(DetectorConfig(head_channels=16, embed_dim=8)).eval()
    v = validation.validate(model, [(s, read_gt(s)) for s in seqs], INPUT, (2, 4),
                            grid=[dict(DETECTOR_BYTE_DEFAULTS)])
    assert made == [1] and v.frames == (2, 4)
