"""The query-based arm (MOTIP + PS-Track): deformable attention against a naive reference,
shapes through the model, a short overfit on synthetic clips of drawn squares (the loss
falls, the ID decoder gives the identities back), and the inference rules of appendix A."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torchvision.ops import box_convert

from pstrack.errors import PstrackError
from pstrack.model.losses import l1_box_loss
from pstrack.model.motip import (
    MotipConfig,
    build_motip,
    compiled_kernel,
    load_motip,
    load_motip_config,
    motip_param_groups,
    ms_deform_attn,
    ms_deform_attn_torch,
)
from pstrack.model.motip.criterion import (
    build_id_tokens,
    detection_losses,
    id_cross_entropy,
    pad_problems,
    switch_permutation,
)
from pstrack.model.motip.matcher import MatchCosts, hungarian_match, normalise_targets
from pstrack.track.motip_tracker import DROPPED, NEWBORN, MotipTracker, assign_ids

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "motip_tiny.yaml"
SIZE = 64                                   # test frames are SIZE x SIZE pixels


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_config(**changes) -> MotipConfig:
    return dataclasses.replace(load_motip_config(TINY), **changes)


# -- synthetic clips: coloured squares moving over a grey background ------------------------
COLOURS = [(230, 40, 40), (40, 200, 60), (50, 80, 230), (230, 220, 40), (200, 60, 200), (40, 210, 210)]


def square_clips(num_seqs: int = 2, length: int = 4, objects: int = 3, seed: int = 0):
    """``(num_seqs, T, 3, SIZE, SIZE)`` frames in [0, 1] and per clip ``T`` target dicts
    (pixels: points = box centres, xyxy boxes, S_joint < 1, one failed pseudo box)."""
    rng = np.random.default_rng(seed)
    clips, targets = [], []
    for s in range(num_seqs):
        pos = rng.uniform(14, SIZE - 14, (objects, 2))
        vel = rng.uniform(-3, 3, (objects, 2))
        half = rng.uniform(5, 8, objects)
        frames, clip_t = [], []
        for t in range(length):
            img = np.full((SIZE, SIZE, 3), 90, np.uint8)
            centre = np.clip(pos + vel * t, 10, SIZE - 10)
            boxes = np.concatenate([centre - half[:, None], centre + half[:, None]], 1)
            for i, (x0, y0, x1, y1) in enumerate(np.round(boxes).astype(int)):
                img[y0:y1, x0:x1] = COLOURS[(s * objects + i) % len(COLOURS)]
            scores = np.linspace(1.0, 0.6, objects).astype(np.float32)
            if s == 1 and t == 2:
                scores[1] = 0.0                      # a failed pseudo box: point only
            frames.append(torch.from_numpy(img).permute(2, 0, 1).float() / 255.0)
            clip_t.append({"points": torch.tensor(centre, dtype=torch.float32),
                           "ids": torch.arange(objects) + 10 * s,
                           "boxes": torch.tensor(boxes, dtype=torch.float32),
                           "box_scores": torch.from_numpy(scores)})
        clips.append(torch.stack(frames))
        targets.append(clip_t)
    return torch.stack(clips), targets


# -- deformable attention ------------------------------------------------------------------
def naive_ms_deform_attn(value, shapes, locations, weights):
    """Bilinear sampling by explicit loops: pixel centres at (i + 0.5) / size, zero outside."""
    b, _, heads, c = value.shape
    _, q, _, levels, points, _ = locations.shape
    starts = np.cumsum([0] + [h * w for h, w in shapes])
    out = torch.zeros(b, q, heads, c, dtype=value.dtype)
    for bi in range(b):
        for qi in range(q):
            for hi in range(heads):
                for li, (h, w) in enumerate(shapes):
                    v = value[bi, starts[li]:starts[li + 1], hi].reshape(h, w, c)
                    for pi in range(points):
                        x = float(locations[bi, qi, hi, li, pi, 0]) * w - 0.5
                        y = float(locations[bi, qi, hi, li, pi, 1]) * h - 0.5
                        x0, y0 = math.floor(x), math.floor(y)
                        sample = torch.zeros(c, dtype=value.dtype)
                        for yy, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
                            for xx, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
                                if 0 <= yy < h and 0 <= xx < w:
                                    sample = sample + wy * wx * v[yy, xx]
                        out[bi, qi, hi] += weights[bi, qi, hi, li, pi] * sample
    return out.reshape(b, q, heads * c)


def test_deformable_attention_equals_naive_reference():
    g = torch.Generator().manual_seed(0)
    shapes = [(3, 5), (2, 3), (1, 2)]
    b, q, heads, c, points = 2, 3, 2, 4, 3
    s = sum(h * w for h, w in shapes)
    value = torch.randn(b, s, heads, c, generator=g, dtype=torch.float64)
    loc = torch.rand(b, q, heads, len(shapes), points, 2, generator=g, dtype=torch.float64) * 1.3 - 0.15
    weights = torch.rand(b, q, heads, len(shapes), points, generator=g, dtype=torch.float64)
    weights = weights / weights.sum(dim=(-1, -2), keepdim=True)
    got = ms_deform_attn_torch(value, shapes, loc, weights)
    want = naive_ms_deform_attn(value, shapes, loc, weights)
    assert got.shape == (b, q, heads * c)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)
    assert torch.equal(ms_deform_attn(value, shapes, loc, weights, impl="torch"), got)
    # gradients flow to values, locations and weights as finite differences say
    args = (value[:1, :, :1, :2].clone().requires_grad_(), loc[:1, :2, :1].clone().requires_grad_(),
            weights[:1, :2, :1].clone().requires_grad_())
    assert torch.autograd.gradcheck(lambda v, l, w: ms_deform_attn_torch(v, shapes, l, w), args)


def test_compiled_kernel_request_without_kernel_is_an_error():
    if compiled_kernel() is not None:
        pytest.skip("a compiled MultiScaleDeformableAttention kernel is installed here")
    value = torch.zeros(1, 1, 1, 1)
    with pytest.raises(PstrackError, match="not installed"):
        ms_deform_attn(value, [(1, 1)], torch.zeros(1, 1, 1, 1, 1, 2), torch.ones(1, 1, 1, 1, 1),
                       impl="compiled")


# -- configs -------------------------------------------------------------------------------
def test_config_files_load_and_fit_the_train_config():
    import yaml

    from pstrack.train.config import TrainConfig

    train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for name in ("motip_tiny.yaml", "motip_dancetrack.yaml"):
        path = ROOT / "configs" / name
        cfg = load_motip_config(path)
        top = yaml.safe_load(path.read_text())
        assert top["arch"] == "motip"
        assert set(top) - {"arch"} <= train_fields, name
        assert (cfg.det_thresh, cfg.newborn_thresh, cfg.id_thresh) == (0.3, 0.6, 0.2)
    paper = load_motip_config(ROOT / "configs" / "motip_dancetrack.yaml")
    assert (paper.enc_layers, paper.dec_layers, paper.num_queries, paper.num_feature_levels) == (6, 6, 300, 4)
    assert paper.miss_tolerance == 30 and paper.backbone == "resnet50"
    with pytest.raises(PstrackError, match="box_loss"):
        tiny_config(box_loss="smooth")
    with pytest.raises(PstrackError, match="unknown MOTIP settings"):
        load_motip_config(TINY, overrides={"not_a_field": 1})


# -- model shapes ----------------------------------------------------------------------------
def test_shapes_through_the_whole_model():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = build_motip(cfg)
    clips, targets = square_clips(num_seqs=2, length=3)
    model.eval()
    out = model.raw_outputs(clips[0])
    q, d = cfg.num_queries, cfg.d_model
    assert out["pred_logits"].shape == (3, q, 1) and out["pred_boxes"].shape == (3, q, 4)
    assert out["embeddings"].shape == (3, q, d) and len(out["aux"]) == cfg.dec_layers - 1
    assert float(out["pred_boxes"][..., :2].std(dim=1).min()) > 1e-3   # the queries look at different places
    assert model.pewa_applied is False
    dets = model(clips[0])
    assert len(dets) == 3 and dets[0]["boxes"].shape[1] == 4
    assert dets[0]["embeddings"].shape[1] == d

    model.train()
    losses = model(clips, targets)
    assert set(losses) == {"loss", "loss_cls", "loss_reg", "loss_id"}
    assert all(bool(torch.isfinite(v)) and v.dim() == 0 for v in losses.values())
    want = cfg.lambda_reg * losses["loss_reg"] + cfg.lambda_cls * losses["loss_cls"] + cfg.lambda_id * losses["loss_id"]
    torch.testing.assert_close(losses["loss"], want)
    assert model.pewa_applied is True
    losses["loss"].backward()
    for part in ("backbone.layer1.0.conv1.weight", "pewa.layer3.phi.0.weight",
                 "encoder.0.attn.sampling_offsets.weight", "id_decoder.cross_attn.0.q.weight",
                 "id_decoder.adapter.block1.lin1.weight"):
        grad = dict(model.named_parameters())[part].grad
        assert grad is not None and float(grad.abs().sum()) > 0, part
    groups = motip_param_groups(model, 1e-4, 0.1)
    assert sum(len(g["params"]) for g in groups) == len([p for p in model.parameters() if p.requires_grad])
    with pytest.raises(PstrackError, match="multiples of 32"):
        model(torch.zeros(1, 2, 3, 40, 64), [[{"points": torch.zeros(0, 2)}] * 2])


def test_pewa_weights_are_optional_when_loading(tmp_path):
    torch.manual_seed(0)
    trained = build_motip(tiny_config())
    path = tmp_path / "model.pt"
    torch.save(trained.state_dict(), path)
    plain = load_motip(tiny_config(use_pewa=False), path)
    assert plain.pewa is None
    clip = square_clips(1, 1)[0][0]
    trained.eval()
    torch.testing.assert_close(plain.eval().raw_outputs(clip)["pred_boxes"],
                               trained.raw_outputs(clip)["pred_boxes"])


# -- matching and losses ---------------------------------------------------------------------
def test_failed_pseudo_box_is_matched_by_its_point_and_not_regressed():
    h = w = 100
    # query 0: a big box centred at (20, 20); query 1: small box at (70, 70); query 2 far away
    boxes = torch.tensor([[0.2, 0.2, 0.5, 0.5], [0.7, 0.7, 0.1, 0.1], [0.95, 0.05, 0.05, 0.05]])
    logits = torch.zeros(3)
    target = {"points": torch.tensor([[71.0, 69.0], [25.0, 18.0]]),
              "boxes": torch.tensor([[0.0, 0.0, 1.0, 1.0], [5.0, 0.0, 45.0, 40.0]]),
              "box_scores": torch.tensor([0.0, 0.8])}
    norm = normalise_targets(target, (h, w), "cpu")
    assert norm["has_box"].tolist() == [False, True]
    qi, tj = hungarian_match(logits, boxes, norm, MatchCosts())
    assert dict(zip(tj.tolist(), qi.tolist())) == {0: 1, 1: 0}
    cfg = tiny_config()
    args = (logits[None, :, None], boxes[None], [target], [norm], [(qi, tj)], (h, w), cfg)
    cls_a, reg_a = detection_losses(*args)
    garbage = dict(target, boxes=torch.tensor([[50.0, 50.0, 99.0, 60.0], [5.0, 0.0, 45.0, 40.0]]))
    cls_b, reg_b = detection_losses(logits[None, :, None], boxes[None], [garbage], [norm], [(qi, tj)], (h, w), cfg)
    assert float(reg_a) == float(reg_b) and float(cls_a) == float(cls_b)
    assert float(reg_a) != 0.0


def test_box_baseline_l1_is_deformable_detrs_image_normalised_l1():
    # The box-supervised baseline's L1 must be Deformable DETR's: |cxcywh / image size|, not
    # the dense detector's error over the target box's size (5-8x larger for small boxes,
    # which under lambda_reg = 5 kept the baseline's scores under the newborn threshold).
    h, w = 128, 160
    boxes = torch.tensor([[[0.30, 0.40, 0.10, 0.20], [0.8, 0.8, 0.1, 0.1]]])   # cxcywh, normalised
    target = {"points": torch.tensor([[56.0, 51.2]]),
              "boxes": torch.tensor([[40.0, 38.4, 60.0, 70.4]]),            # 20 x 32 px box
              "box_scores": torch.tensor([1.0])}
    norm = normalise_targets(target, (h, w), "cpu")
    match = [(torch.tensor([0]), torch.tensor([0]))]
    cfg = tiny_config(box_loss="l1", lambda_giou=0.0)
    _, reg = detection_losses(torch.zeros(1, 2, 1), boxes, [target], [norm], match, (h, w), cfg)
    expected = (boxes[0, 0] - norm["boxes"][0]).abs().sum()
    assert float(reg) == pytest.approx(float(expected), rel=1e-5)
    pixels = box_convert(boxes[0, :1], "cxcywh", "xyxy") * torch.tensor([w, h, w, h])
    assert float(reg) < 0.3 * float(l1_box_loss(pixels, target["boxes"]))     # the old term


def test_initial_boxes_take_the_size_bias_once():
    # Deformable DETR's refinement: only the first layer's size bias is -2, each later layer
    # adds its (zero-initialised) delta to the box before it, so every layer starts at
    # sigmoid(-2) of the image, not sigmoid(-2 * layers)
    torch.manual_seed(0)
    cfg = tiny_config(dec_layers=3)
    model = build_motip(cfg).eval()
    with torch.no_grad():
        out = model.raw_outputs(torch.rand(1, 3, 64, 64))
    expected = 1 / (1 + math.exp(2.0))
    for layer in out["aux"] + [out]:
        assert torch.allclose(layer["pred_boxes"][..., 2:], torch.full_like(layer["pred_boxes"][..., 2:], expected),
                              atol=1e-5)


def test_id_tokens_newborn_and_augmentation():
    torch.manual_seed(0)
    emb = torch.randn(3, 5, 4)
    # object 0 in all frames, object 1 from frame 1 on
    index = torch.tensor([[2, -1], [2, 4], [3, 4]])
    (p,) = build_id_tokens(emb, index, num_words=6)
    words = p["traj_labels"].view(3, 2)[0]
    tgt = p["targets"].view(3, 2)
    assert tgt[0].tolist() == [-1, -1]                     # frame 0 is not supervised
    assert tgt[1].tolist() == [int(words[0]), 6]           # object 1 is newborn in frame 1
    assert tgt[2].tolist() == [int(words[0]), int(words[1])]
    torch.testing.assert_close(p["cur_feat"].view(3, 2, 4)[2, 0], emb[2, 3])
    assert p["traj_valid"].view(3, 2)[0].tolist() == [True, False]
    perm = switch_permutation(50, 4, 0.5)
    assert all(sorted(row.tolist()) == [0, 1, 2, 3] for row in perm)
    assert bool((perm != torch.arange(4)).any())
    occluded = build_id_tokens(emb, index, 6, groups=4, occlusion_p=1.0)
    assert any(not bool(q["cur_valid"].all()) for q in occluded if q["cur_valid"].numel())


# -- overfit on two synthetic sequences -------------------------------------------------------
def test_overfit_loss_falls_and_id_decoder_returns_the_identities():
    torch.manual_seed(0)
    cfg = tiny_config(traj_occlusion_p=0.0, traj_switch_p=0.0, id_groups=16, grad_frames=2)
    model = build_motip(cfg).train()
    clips, targets = square_clips(num_seqs=2, length=4)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.0)
    first = None
    for _ in range(8):
        losses = model(clips, targets)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        first = float(losses["loss"].detach()) if first is None else first
    assert float(losses["loss"].detach()) < 0.8 * first

    # a short overfit of the identity part on the trained detector's matched embeddings
    model.eval()
    data = []
    for clip, clip_t in zip(clips, targets):
        emb, present, ids = model.matched_embeddings(clip, clip_t)
        index = torch.where(present, torch.arange(len(ids)).expand_as(present), -1)
        data.append((emb, present, ids, index))
    opt = torch.optim.AdamW(model.id_decoder.parameters(), lr=3e-3, weight_decay=0.0)
    for _ in range(100):
        problems = [p for emb, _, _, index in data
                    for p in build_id_tokens(emb, index, cfg.num_id_vocabulary, groups=16)]
        tok = pad_problems(problems, cfg.d_model, "cpu", torch.float32)
        logits = model.id_decoder(tok.traj_feat, tok.traj_labels, tok.traj_times, tok.traj_valid,
                                  tok.cur_feat, tok.cur_times, tok.cur_valid)
        loss = id_cross_entropy(logits, tok.targets, aux=True)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.2

    # inference path: feed each sequence's matched embeddings to the tracker frame by frame
    model.eval()
    tracker = MotipTracker(model)
    for emb, present, ids, _ in data:
        tracker.reset()
        seen: dict[int, int] = {}
        for t in range(emb.shape[0]):
            n = int(present[t].sum())
            tracks = tracker.step(torch.zeros(n, 4), torch.full((n,), 0.9), emb[t][present[t]])
            assert len(tracks) == n
            for obj, track_id in zip(np.asarray(ids)[present[t].numpy()], tracks.ids):
                assert seen.setdefault(int(obj), int(track_id)) == int(track_id)
        assert len(set(seen.values())) == len(seen) == len(ids)


# -- inference rules (appendix A) --------------------------------------------------------------
def test_assign_ids_object_max_thresholds():
    k = 8
    probs = np.full((6, k + 1), 0.01)
    probs[0, 3] = 0.90    # continues word 3
    probs[1, 3] = 0.50    # also claims 3, weaker -> newborn (score 0.7 > 0.6: kept)
    probs[2, 5] = 0.15    # word 5 but below id_thresh 0.2 -> newborn, score 0.5 -> dropped
    probs[3, 7] = 0.80    # word 7 is not in the history -> newborn, score 0.65 kept
    probs[4, k] = 0.90    # the newborn word -> newborn, score 0.6 is not > 0.6 -> dropped
    probs[5, 1] = 0.20    # exactly id_thresh -> continues word 1
    scores = np.array([0.4, 0.7, 0.5, 0.65, 0.6, 0.35])
    words = assign_ids(probs, scores, history_words={1, 3, 5}, id_thresh=0.2, newborn_thresh=0.6)
    assert words.tolist() == [3, NEWBORN, DROPPED, NEWBORN, DROPPED, 1]
    # without history everything is a newborn candidate
    assert assign_ids(probs, scores, set()).tolist() == [DROPPED, NEWBORN, DROPPED, NEWBORN, DROPPED, DROPPED]
    assert assign_ids(np.zeros((0, k + 1)), np.zeros(0), {1}).shape == (0,)


def test_assign_ids_hungarian_is_one_to_one():
    probs = np.array([[0.50, 0.45, 0.05],      # K = 2, last column: newborn
                      [0.55, 0.05, 0.40]])
    scores = np.array([0.9, 0.9])
    # object-max: both want word 0, the more probable claim wins, the other is newborn
    assert assign_ids(probs, scores, {0, 1}, protocol="object-max").tolist() == [NEWBORN, 0]
    # hungarian: 0.45 + 0.55 beats 0.50 + 0.40 (newborn): detection 0 takes word 1
    assert assign_ids(probs, scores, {0, 1}, protocol="hungarian").tolist() == [1, 0]
    # word 1 outside the history cannot be taken: 0.50 + 0.40 (newborn) beats 0.55 + 0.05
    assert assign_ids(probs, scores, {0}, protocol="hungarian").tolist() == [0, NEWBORN]
    with pytest.raises(PstrackError):
        assign_ids(probs, scores, {0}, protocol="greedy")


class _FixedProbs:
    """Stands in for the ID decoder: the next frame's probabilities, set by the test."""

    def __init__(self):
        self.probs = None

    def __call__(self, embeddings, now):
        return torch.as_tensor(self.probs, dtype=torch.float32)


def test_tracker_ids_newborn_words_and_miss_tolerance():
    torch.manual_seed(0)
    model = build_motip(tiny_config(num_id_vocabulary=3, miss_tolerance=3))
    tracker = MotipTracker(model)
    fixed = _FixedProbs()
    tracker.id_probabilities = fixed
    k = 3
    box = torch.tensor([[0.0, 0.0, 10.0, 10.0]]).repeat(3, 1)
    emb = torch.zeros(3, model.cfg.d_model)
    # frame 0: two confident newborns and one below newborn_thresh
    tr = tracker.step(box, torch.tensor([0.9, 0.8, 0.5]), emb)
    assert tr.ids.tolist() == [1, 2]
    w1, w2 = (int(w) for w in tracker.history[-1][1])
    # frame 1: detections swap places; the ID decoder says so
    p = np.full((2, k + 1), 0.01)
    p[0, w2], p[1, w1] = 0.9, 0.9
    fixed.probs = p
    tr = tracker.step(box[:2], torch.tensor([0.7, 0.7]), emb[:2])
    assert tr.ids.tolist() == [2, 1]
    # three empty frames: the tracks stay within miss_tolerance ...
    for _ in range(2):
        assert len(tracker.step(box[:0], torch.zeros(0), emb[:0])) == 0
    fixed.probs = p[:1]
    assert tracker.step(box[:1], torch.tensor([0.9]), emb[:1]).ids.tolist() == [2]
    # ... and end after it: the same word now starts a new track
    for _ in range(3):
        tracker.step(box[:0], torch.zeros(0), emb[:0])
    tr = tracker.step(box[:1], torch.tensor([0.9]), emb[:1])
    assert tr.ids.tolist() == [3]
    # the vocabulary holds 3 words: newborns beyond the free words are dropped
    tracker.reset()
    tr = tracker.step(box.repeat(2, 1), torch.full((6,), 0.9), torch.zeros(6, model.cfg.d_model))
    assert tr.ids.tolist() == [1, 2, 3]


def test_update_applies_the_detection_threshold_and_writes_mot(tmp_path):
    from helpers import make_sequence
    from pstrack.data.motio import read_mot
    from pstrack.data.sequence import open_sequence
    from pstrack.model.inference import MotipInference
    from pstrack.track.base import Detections
    from pstrack.track.sequence import track_sequence

    torch.manual_seed(0)
    model = build_motip(tiny_config())
    with torch.no_grad():                       # every query confident: newborns fill the vocabulary
        model.class_embed[-1].bias.fill_(3.0)
    detector = MotipInference(model, (64, 64))
    tracker = MotipTracker(model)
    frame = (square_clips(1, 1)[0][0, 0] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()

    def update():
        (det,) = detector.detect_frames([frame])
        return tracker.update(Detections(det["boxes"], det["scores"], det["embeddings"]))

    tr = update()
    assert len(tr) == model.cfg.num_id_vocabulary and bool((tr.scores > 0.3).all())
    assert sorted(tr.ids.tolist()) == list(range(1, len(tr) + 1))
    with torch.no_grad():                       # nothing above det_thresh: no tracks
        model.class_embed[-1].bias.fill_(-5.0)
    assert len(update()) == 0
    with torch.no_grad():
        model.class_embed[-1].bias.fill_(3.0)
    seq = open_sequence(make_sequence(tmp_path, frames=3, width=64, height=48))
    res = track_sequence(detector, MotipTracker(model), seq, batch_size=1)
    assert res.frames == 3 and len(res.ids) > 0
    assert bool((res.xyxy[:, 2] <= 64).all() and (res.xyxy[:, 3] <= 48).all())
    path = res.write(tmp_path / "out" / "seq01.txt")
    table = read_mot(path)
    assert len(table.frame) == len(res.ids)
    assert path.read_text().splitlines()[0].endswith(",-1,-1,-1")
