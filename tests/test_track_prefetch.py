"""The tracking loop reads the next frames on a second thread while the network runs: the
tracks and detections are those of the plain loop; errors from the reading thread reach
the caller; the bf16 CPU path runs its network in bf16 and stays near float32."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pstrack.data.sequence import find_sequences
from pstrack.data.synthetic import generate_dataset
from pstrack.errors import PstrackError
from pstrack.model.detector import DetectorConfig, PointDetector
from pstrack.model.inference import DenseInference
from pstrack.track.dataset import make_association
from pstrack.track.sequence import track_sequence

INPUT = (96, 128)
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("prefetch")
    generate_dataset(root / "d", num_seqs=1, num_frames=13, num_objects=3, width=160, height=120, seed=4)
    return find_sequences(root / "d")[0]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return PointDetector(DetectorConfig(head_channels=16, embed_dim=8, score_threshold=0.1,
                                        max_detections=15)).eval()


def _run(detector, seq, prefetch):
    return track_sequence(detector, make_association("byte", seq.fps, high_score_threshold=0.1,
                                                     new_track_threshold=0.1),
                          seq, batch_size=4, keep_detections=True, prefetch=prefetch)


def test_prefetch_gives_the_same_tracks_and_detections(seq, model):
    detector = DenseInference(model, INPUT, "cpu", batch_size=4)
    plain, fast = _run(detector, seq, False), _run(detector, seq, True)
    assert fast.frames == plain.frames == 13                  # 4 + 4 + 4 + 1: a short last batch
    assert len(plain.ids) > 0, "the random detector should give tracks to compare"
    for name in ("frame", "ids", "xyxy", "scores"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(plain, name))
    assert set(fast.detections) == set(plain.detections) == set(seq.frame_numbers)
    for k, d in plain.detections.items():
        for key in ("boxes", "scores", "embeddings"):
            np.testing.assert_array_equal(fast.detections[k][key], d[key])
    assert fast.wall_seconds >= fast.detector_seconds > 0 and fast.fps > 0


def test_a_detector_without_prepare_frames_is_fed_frames(seq, model):
    class FramesOnly:
        def __init__(self, inner):
            self.inner, self.sizes = inner, []

        def detect_frames(self, frames):
            self.sizes.append(len(frames))
            assert all(f.dtype == np.uint8 and f.shape == (120, 160, 3) for f in frames)
            return self.inner.detect_frames(frames)

    wrapped = FramesOnly(DenseInference(model, INPUT, "cpu"))
    res = _run(wrapped, seq, True)
    assert wrapped.sizes == [4, 4, 4, 1]
    plain = _run(DenseInference(model, INPUT, "cpu"), seq, False)
    np.testing.assert_array_equal(res.xyxy, plain.xyxy)


def test_an_error_on_the_reading_thread_reaches_the_caller(seq, model, monkeypatch):
    real = seq.frame

    def frame(k):
        if k == 6:
            raise PstrackError("unreadable frame in video", seq.path, frame=k)
        return real(k)

    monkeypatch.setattr(seq, "frame", frame)
    with pytest.raises(PstrackError, match="unreadable frame"):
        _run(DenseInference(model, INPUT, "cpu"), seq, True)


def test_bf16_runs_the_network_in_bf16_near_float32(seq, model):
    fp32 = DenseInference(model, INPUT, "cpu", batch_size=2)
    bf16 = DenseInference(model, INPUT, "cpu", batch_size=2, bf16=True)
    assert bf16.optimized
    batch, _ = bf16.prepare_frames([seq.frame(1), seq.frame(2)])
    with torch.no_grad():
        maps = bf16.maps(bf16._network_input(batch))
        ref = fp32.maps(batch)
    assert maps[0].dtype == torch.bfloat16
    assert next(model.parameters()).dtype == torch.float32      # the model itself is untouched
    # the heat-map logits stay within bf16's precision of float32's
    err = (maps[0].float() - ref[0]).abs().max().item()
    assert 0 < err <= 0.05 * ref[0].abs().max().item() + 0.05
