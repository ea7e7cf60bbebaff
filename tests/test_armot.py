"""The autoregressive arm (AR-MOT + PS-Track): configs, shapes through the model, the
sequence's masks (no ID position attends to a later object; memory tokens never see a
later frame; a clip's frame problem holds only earlier frames), constrained decoding (an ID
token once per frame, newborn and miss-tolerance rules), a short overfit after which the
decoder gives the training identities back, the CLI train -> track on a dataset whose gt
files are deleted (points mode), and the swappable Hugging Face LM with LoRA."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import forbid_gt
from test_motip import square_clips

from pstrack.boxes import xywh_to_xyxy, xyxy_to_xywh
from pstrack.errors import PstrackError
from pstrack.model.armot import ARMOT, ArmotConfig, build_armot, load_armot_config
from pstrack.model.armot.armot import TRACKING_PARTS
from pstrack.model.armot.memory import clip_problems, ema_update
from pstrack.model.armot.sequence import FrameProblem, assemble, attention_mask
from pstrack.model.motip.criterion import clip_objects, frame_targets, match_layer
from pstrack.track.armot_tracker import (
    CONTINUE,
    DROPPED,
    NEWBORN,
    ArmotTracker,
    constrained_choice,
    greedy_decode,
)
from pstrack.track.base import Detections
from pstrack.track.interpolate import DEFAULT_MAX_GAP, fill_track_gaps
from pstrack.track.smoothing import DEFAULT_SMOOTH_SECONDS, smooth_track_boxes
from pstrack.train import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "armot_tiny.yaml"
PAPER = ROOT / "configs" / "armot_dancetrack.yaml"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_config(**changes) -> ArmotConfig:
    return dataclasses.replace(load_armot_config(TINY), **changes)


def random_problem(d: int, m: int = 5, g: int = 4, n: int = 4, k: int = 8, seed: int = 0) -> FrameProblem:
    gen = torch.Generator().manual_seed(seed)
    return FrameProblem(memory=torch.randn(m, d, generator=gen),
                        memory_slots=torch.randint(0, k, (m,), generator=gen),
                        memory_gaps=torch.tensor([1, 1, 2, 3, 6][:m]),
                        memory_fused=torch.tensor([False, False, False, False, True][:m]),
                        image=torch.randn(g, d, generator=gen), objects=torch.randn(n, d, generator=gen),
                        id_inputs=torch.randint(0, k + 1, (n,), generator=gen))


def test_config_files_load_and_fit_the_train_config():
    tiny, paper = load_armot_config(TINY), load_armot_config(PAPER)
    assert (tiny.lm_dim, tiny.id_channels) == (64, 32) and tiny.raa and tiny.lm_path is None
    # the notes' defaults at the paper size
    assert (paper.num_id_vocabulary, paper.memory_frames, paper.fuse_decay, paper.image_grid) == (50, 8, 0.9, 16)
    assert (paper.lm_layers, paper.lm_dim, paper.lm_heads, paper.miss_tolerance) == (6, 512, 8, 30)
    assert (paper.det_thresh, paper.newborn_thresh, paper.id_thresh) == (0.3, 0.6, 0.2)
    import yaml
    raw = yaml.safe_load(TINY.read_text())
    cfg = TrainConfig(**{k: v for k, v in raw.items() if k != "model"}, model=raw["model"])
    assert isinstance(cfg.model_config(), ArmotConfig) and cfg.model_config().frozen_bn is False
    with pytest.raises(PstrackError, match="lora_r needs lm_path"):
        tiny_config(lora_r=4)
    with pytest.raises(PstrackError, match="unknown AR-MOT settings"):
        TrainConfig(arch="armot", model={"lm_widht": 3}).model_config()


def test_shapes_through_the_whole_model():
    torch.manual_seed(0)
    for raa in (True, False):
        cfg = tiny_config(raa=raa)
        model = build_armot(cfg).train()
        clips, targets = square_clips(num_seqs=2, length=4)
        losses = model(clips, targets)
        assert set(losses) == {"loss", "loss_cls", "loss_reg", "loss_id"}
        assert all(torch.isfinite(v) and v.ndim == 0 for v in losses.values())
        losses["loss"].backward()
        assert model.lm.blocks[0].qkv.weight.grad.abs().sum() > 0
        assert model.object_tokenizer.adapter.lin1.weight.grad.abs().sum() > 0
        assert (model.raa is not None) == raa
        model.eval()
        dets = model(clips[0, :2])
        assert len(dets) == 2
        for det in dets:
            n = len(det["scores"])
            assert det["boxes"].shape == (n, 4) and det["embeddings"].shape == (n, cfg.lm_dim)
            assert det["image_tokens"].shape[-1] == cfg.lm_dim and det["image_tokens"].shape[0] <= cfg.image_grid ** 2
    with pytest.raises(PstrackError, match="clip targets"):
        model.train()(clips)


def test_no_id_position_attends_to_a_later_object():
    cfg = tiny_config()
    model = build_armot(cfg).eval()
    p = random_problem(cfg.lm_dim, k=cfg.num_id_vocabulary)
    batch = assemble([p], cfg.lm_dim, "cpu", torch.float32)
    allowed = attention_mask(batch.times, batch.ranks, batch.valid)[0]
    m, g, n = len(p.memory), len(p.image), len(p.objects)
    obj = m + g + 2 * torch.arange(n)
    assert torch.equal(batch.object_pos[0], obj)
    for j in range(n):
        later = torch.arange(obj[j] + 1, m + g + 2 * n)       # ID_j, E_{j+1}, ID_{j+1}, ...
        assert not allowed[obj[j], later].any()
        assert allowed[obj[j], :obj[j] + 1].all()            # memory, image, earlier objects, itself
        assert allowed[obj[j] + 1, :obj[j] + 2].all() and not allowed[obj[j] + 1, obj[j] + 2:].any()
    assert not allowed[m:m + g, m + g:].any()                # image tokens see no object
    # and the model honours it: changing later objects and ID tokens leaves earlier logits alone
    with torch.no_grad():
        base, _ = model.id_logits([p])
        for j in range(n):
            q = dataclasses.replace(p, objects=p.objects.clone(), id_inputs=p.id_inputs.clone())
            q.objects[j + 1:] += 5.0
            q.id_inputs[j:] = (q.id_inputs[j:] + 1) % (cfg.num_id_vocabulary + 1)
            other, _ = model.id_logits([q])
            assert torch.allclose(other[0, :j + 1], base[0, :j + 1], atol=1e-5)
            if j + 1 < n:
                assert not torch.allclose(other[0, j + 1:], base[0, j + 1:], atol=1e-5)


def test_the_time_mask_holds():
    cfg = tiny_config()
    p = random_problem(cfg.lm_dim, k=cfg.num_id_vocabulary)
    batch = assemble([p, random_problem(cfg.lm_dim, m=2, n=1, seed=1)], cfg.lm_dim, "cpu", torch.float32)
    allowed = attention_mask(batch.times, batch.ranks, batch.valid)
    tau = batch.times
    later = tau[:, None, :] > tau[:, :, None]                # key from a later frame than the query
    assert not (allowed & later).any()
    assert not (allowed & ~batch.valid[:, None, :] & ~torch.eye(allowed.shape[1], dtype=torch.bool)).any()
    # a clip's frame problem holds only earlier frames: changing frames >= i changes nothing of frame i
    t, n, d = 6, 3, cfg.lm_dim
    tokens, image = torch.randn(t, n, d), torch.randn(t, 4, d)
    present = torch.ones(t, n, dtype=torch.bool)
    present[1:4, 2] = False                                  # object 2 unseen: fused at frames 3, 4
    scores = torch.rand(t, n)

    def problems(tok, img):
        torch.manual_seed(3)
        return clip_problems(tok, present, scores, img, cfg.num_id_vocabulary, memory_frames=2,
                             miss_tolerance=4, fuse_decay=0.9, groups=2)
    base = problems(tokens, image)
    assert len(base) == 2 * (t - 1)
    frame_of = [1 + (i % (t - 1)) for i in range(len(base))]
    for i in range(1, t):
        tok2, img2 = tokens.clone(), image.clone()
        tok2[i + 1:] += 3.0
        img2[i + 1:] += 3.0
        tok2[i] += 1.0                                       # the current frame's own tokens change ...
        other = problems(tok2, img2)
        for a, b, f in zip(base, other, frame_of):
            if f == i:                                       # ... but its memory does not
                assert torch.equal(a.memory, b.memory) and torch.equal(a.memory_gaps, b.memory_gaps)
                assert torch.equal(a.targets, b.targets)
    # gaps stay within T, and the fused token of object 2 (unseen for 3 frames) is its EMA
    for prob, f in zip(base, frame_of):
        win = ~prob.memory_fused
        assert (prob.memory_gaps[win] <= 2).all() and (prob.memory_gaps[prob.memory_fused] > 2).all()
        assert (prob.memory_gaps <= 4).all()
    assert [int(p.memory_fused.sum()) for p in base[:t - 1]] == [0, 0, 1, 1, 0]
    frame4 = base[3]
    assert torch.allclose(frame4.memory[frame4.memory_fused][0], tokens[0, 2])   # one sighting: EMA = it
    assert int(frame4.memory_gaps[frame4.memory_fused][0]) == 4
    assert (frame4.targets < cfg.num_id_vocabulary).all()    # object 2 is in memory: its slot
    # an object first seen in frame 3 is <new> there and its slot from frame 4 on
    late = present.clone()
    late[:3, 0] = False
    torch.manual_seed(3)
    probs = clip_problems(tokens, late, scores, image, cfg.num_id_vocabulary, 2, 4, 0.9, groups=1)
    new = cfg.num_id_vocabulary
    assert [int((p.targets == new).sum()) for p in probs] == [0, 0, 1, 0, 0]
    assert len(probs[3].targets) == 3 and set(probs[3].targets.tolist()) == set(probs[3].memory_slots.tolist())
    assert torch.allclose(ema_update(tokens[0, 2], tokens[5, 2], 0.9), 0.9 * tokens[0, 2] + 0.1 * tokens[5, 2])
    # without a memory entry an object's target is <new>; with one, the slot it was given
    first = base[0]
    assert int((first.targets == cfg.num_id_vocabulary).sum()) == 0 and len(first.targets) == 2
    assert torch.equal(first.id_inputs, first.targets)


def test_constrained_choice_rules():
    k = 4
    logits = torch.tensor([5.0, 0.0, 0.0, 0.0, 0.0])          # slot 0 strongly preferred
    assert constrained_choice(logits, [0, 1], 0.2, 0.9, 0.6) == (CONTINUE, 0)
    assert constrained_choice(logits, [1, 2], 0.2, 0.9, 0.6) == (CONTINUE, 1)   # 0 is used: 1/3 each
    assert constrained_choice(logits, [1, 2], 0.5, 0.9, 0.6) == (NEWBORN, -1)   # low best probability
    assert constrained_choice(logits, [1, 2], 0.5, 0.5, 0.6) == (DROPPED, -1)   # ... below newborn
    new_wins = torch.tensor([0.0, 0.0, 0.0, 0.0, 9.0])
    assert constrained_choice(new_wins, [0, 1, 2, 3], 0.2, 0.7, 0.6) == (NEWBORN, -1)
    assert constrained_choice(logits, [], 0.0, 0.7, 0.6) == (NEWBORN, -1)      # nothing to continue
    assert k == len(logits) - 1


def test_an_id_token_is_never_emitted_twice_in_a_frame(monkeypatch):
    cfg = tiny_config(miss_tolerance=3, memory_frames=2)
    model = build_armot(cfg).eval()

    def always_slot0(problems):                               # the LM wants slot 0 for everyone
        n = len(problems[0].objects)
        logits = torch.zeros(1, n, cfg.num_id_vocabulary + 1)
        logits[..., 0] = 20.0
        return logits, torch.full((1, n), -1)
    monkeypatch.setattr(model, "id_logits", always_slot0)
    tracker = ArmotTracker(model, id_thresh=0.9)
    d, g = cfg.lm_dim, 4

    def frame(scores):
        n = len(scores)
        return Detections(np.tile([[0, 0, 4, 4]], (n, 1)), scores, np.random.rand(n, d), np.random.rand(g, d))
    first = tracker.update(frame([0.9, 0.8, 0.7, 0.5, 0.2]))   # 0.2 is below det_thresh, 0.5 below newborn
    assert first.ids.tolist() == [1, 2, 3]
    assert sorted(tr.slot for tr in tracker.tracks) == [0, 1, 2]
    second = tracker.update(frame([0.95, 0.9, 0.65, 0.4]))
    # slot 0 goes to the best detection only; the others' best allowed probability is 1/3 < 0.9
    assert second.ids.tolist() == [1, 4, 5] and len(set(second.ids.tolist())) == len(second.ids)
    by_slot = {tr.slot: tr.track_id for tr in tracker.tracks}
    assert by_slot[0] == 1 and by_slot[3] == 4 and by_slot[4] == 5
    for _ in range(3):                                        # miss tolerance 3: still alive
        assert len(tracker.update(frame([]))) == 0
    assert {tr.track_id for tr in tracker.tracks} == {1, 4, 5}
    tracker.update(frame([]))                                 # the 4th missed frame ends them
    assert tracker.tracks == [] or all(tracker.frame_index - 1 - tr.last_seen <= 3 for tr in tracker.tracks)
    again = tracker.update(frame([0.9]))
    assert again.ids.tolist() == [6] and tracker.tracks[0].slot == 0   # the lowest free slot
    with pytest.raises(PstrackError, match="image tokens"):
        tracker.update(Detections(np.zeros((1, 4)), [0.9], np.zeros((1, d))))


def test_parallel_decoding_equals_one_pass_per_object():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = build_armot(cfg).eval()
    with torch.no_grad():
        model.id_head.weight.mul_(30.0)                       # peaky distributions: many continues
    k = cfg.num_id_vocabulary
    fewer = 0
    for seed in range(6):
        p = random_problem(cfg.lm_dim, m=5, n=6, k=k, seed=seed)
        live = sorted(set(p.memory_slots.tolist()))
        scores = np.linspace(0.95, 0.5, 6)

        def logits_of(inputs, p=p):
            with torch.no_grad():
                return model.id_logits([dataclasses.replace(p, id_inputs=inputs)])[0][0]
        seq, n_seq = greedy_decode(logits_of, scores, live, 0.0, 0.6, k, parallel=False)
        par, n_par = greedy_decode(logits_of, scores, live, 0.0, 0.6, k, parallel=True)
        assert par == seq and n_seq == 6 and n_par <= n_seq
        fewer += n_par < n_seq
        emitted = [slot for kind, slot in seq if kind == CONTINUE]
        assert len(emitted) == len(set(emitted)) and set(emitted) <= set(live)
    assert fewer > 0 and any(kind == CONTINUE for kind, _ in seq)


def matched(model, clip, clip_t):
    """Queries / boxes / scores of a clip's labelled objects ``(T, N, ...)``, present mask,
    the C5 maps and the object ids (eval mode, no gradients)."""
    with torch.no_grad():
        out = model.frame_outputs(clip)
        norm = frame_targets(clip_t, tuple(clip.shape[-2:]), "cpu")
        index, ids = clip_objects(clip_t, match_layer(out["pred_logits"], out["pred_boxes"], norm, model.costs),
                                  model.cfg.num_id_vocabulary)
    q = index.clamp(min=0)
    rows = torch.arange(len(q))[:, None].expand_as(q)
    return (out["embeddings"][rows, q], out["pred_boxes"][rows, q], index >= 0, out["fmap"], ids)


@pytest.mark.slow
def test_overfit_loss_falls_and_the_decoder_gives_the_identities_back():
    torch.manual_seed(0)
    cfg = tiny_config(traj_occlusion_p=0.0, traj_switch_p=0.0, id_groups=8, grad_frames=2, memory_frames=2,
                      miss_tolerance=4)
    model = build_armot(cfg).train()
    clips, targets = square_clips(num_seqs=2, length=6)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.0)
    first = None
    for _ in range(8):
        losses = model(clips, targets)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        first = float(losses["loss"].detach()) if first is None else first
    assert float(losses["loss"].detach()) < 0.8 * first

    # overfit the identity part (tokenizer, alignment, LM) on the trained detector's matches
    model.eval()
    data = [matched(model, clip, clip_t) for clip, clip_t in zip(clips, targets)]
    id_params = [p for name, p in model.named_parameters() if name.split(".")[0] in TRACKING_PARTS]
    opt = torch.optim.AdamW(id_params, lr=3e-3, weight_decay=0.0)
    for _ in range(120):
        problems = []
        for queries, boxes, present, fmap, _ in data:
            obj, image = model.tokens(queries, boxes, fmap)
            problems += clip_problems(obj, present, torch.ones(present.shape), image, cfg.num_id_vocabulary,
                                      cfg.memory_frames, cfg.miss_tolerance, cfg.fuse_decay, groups=8)
        logits, tgt = model.id_logits(problems)
        keep = tgt >= 0
        loss = torch.nn.functional.cross_entropy(logits[keep], tgt[keep])
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.1

    # inference: the tracker decodes each sequence frame by frame and keeps every identity
    tracker = ArmotTracker(model)
    with torch.no_grad():
        for queries, boxes, present, fmap, ids in data:
            tracker.reset()
            obj, image = model.tokens(queries, boxes, fmap)
            seen: dict[int, int] = {}
            for t in range(len(present)):
                cur = torch.nonzero(present[t]).flatten()
                tracks = tracker.step(torch.zeros(len(cur), 4), torch.full((len(cur),), 0.9), obj[t, cur], image[t])
                assert len(tracks) == len(cur)
                for o, track_id in zip(np.asarray(ids)[cur.numpy()], tracks.ids):
                    assert seen.setdefault(int(o), int(track_id)) == int(track_id)
            assert len(set(seen.values())) == len(seen) == len(ids)


@pytest.mark.slow
def test_cli_train_then_track_without_gt(tmp_path, capsys):
    import yaml
    from test_train import _labelled_dataset

    from pstrack.cli import main
    from pstrack.data.motio import read_mot
    from pstrack.data.sequence import find_sequences
    from pstrack.runs import load_model

    data = _labelled_dataset(tmp_path / "data", num_frames=6, seed=7, noise_seed=1)
    run = tmp_path / "run"
    mp = pytest.MonkeyPatch()
    forbid_gt(mp)
    try:
        assert main(["train", "--arch", "armot", "--config", str(TINY), "--data", str(data / "nogt"),
                     "--points", str(data / "points"), "--pseudo", str(data / "pseudo"), "--out", str(run),
                     "--epochs", "1", "--threads", "1", "--quiet"]) == 0
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        assert cfg["arch"] == "armot" and cfg["labels"] == "points"
        assert set(cfg["model"]) == {f.name for f in dataclasses.fields(ArmotConfig)}
        steps = (run / "losses.csv").read_text().splitlines()
        assert steps[0].split(",")[3:] == ["loss", "loss_cls", "loss_reg", "loss_id"]
        assert len(steps) == 1 + 3                          # 2 x (6 - 4 + 1) clips / 2 per step
        # resume continues the run from its checkpoint (one more epoch)
        assert main(["train", "--out", str(run), "--resume", "--epochs", "2", "--threads", "1", "--quiet"]) == 0
        resumed = (run / "losses.csv").read_text().splitlines()
        assert len(resumed) == 1 + 6 and resumed[:4] == steps
        model, loaded = load_model(run)
        assert isinstance(model, ARMOT) and not model.training and loaded["arch"] == "armot"
        saved = torch.load(run / "model.pt", weights_only=True)
        assert all(torch.equal(v, saved[k]) for k, v in model.state_dict().items())
        args = ["track", "--run", str(run), "--data", str(data / "nogt"), "--device", "cpu"]
        assert main(args + ["--out", str(tmp_path / "tracks")]) == 0
        seqs = find_sequences(data / "nogt")
        assert all((tmp_path / "tracks" / f"{s.name}.txt").is_file() for s in seqs)
        # the threshold flags reach the tracker: every query kept and born, K slots at most per frame
        loose = tmp_path / "loose"
        assert main(args + ["--out", str(loose), "--det-thresh", "0", "--newborn-thresh", "0",
                            "--miss-tolerance", "3"]) == 0
        # the dense arm's post-processing (gap filling, then smoothing) applies to AR-MOT runs
        raw = tmp_path / "raw"
        assert main(args + ["--out", str(raw), "--det-thresh", "0", "--newborn-thresh", "0",
                            "--miss-tolerance", "3", "--fill-gaps", "0", "--smooth-seconds", "0"]) == 0
    finally:
        mp.undo()
    k = cfg["model"]["num_id_vocabulary"]
    for s in seqs:
        table = read_mot(loose / f"{s.name}.txt")
        counts = np.bincount(table.frame)
        assert counts[1] == k and counts.max() <= k
        for f in set(table.frame.tolist()):
            ids = table.id[table.frame == f]
            assert len(set(ids.tolist())) == len(ids)
    for s in seqs:
        plain, post = read_mot(raw / f"{s.name}.txt"), read_mot(loose / f"{s.name}.txt")
        frame, ids, xyxy, _ = fill_track_gaps(plain.frame, plain.id, xywh_to_xyxy(plain.xywh), plain.score,
                                              DEFAULT_MAX_GAP)
        xyxy = smooth_track_boxes(frame, ids, xyxy, DEFAULT_SMOOTH_SECONDS * s.fps)
        order = np.lexsort((ids, frame))
        assert np.array_equal(post.frame, frame[order]) and np.array_equal(post.id, ids[order])
        assert np.allclose(post.xywh, xyxy_to_xywh(xyxy[order]), atol=0.02)
        assert not np.allclose(post.xywh, plain.xywh, atol=0.01)
    capsys.readouterr()
    assert main(args + ["--out", str(tmp_path / "e"), "--embeddings"]) == 2


def test_a_local_hugging_face_lm_with_lora(tmp_path):
    transformers = pytest.importorskip("transformers")
    pytest.importorskip("peft")
    torch.manual_seed(0)
    llama = transformers.LlamaConfig(vocab_size=16, hidden_size=48, intermediate_size=64, num_hidden_layers=2,
                                     num_attention_heads=4, num_key_value_heads=4, max_position_embeddings=256)
    transformers.LlamaForCausalLM(llama).save_pretrained(tmp_path / "lm")
    cfg = tiny_config(lm_path=str(tmp_path / "lm"), lora_r=2, lora_targets=("q_proj", "v_proj"))
    model = build_armot(cfg)
    lm_trainable = [n for n, p in model.lm.named_parameters() if p.requires_grad]
    assert lm_trainable and all("lora_" in n or n.startswith("bridge_") for n in lm_trainable)
    clips, targets = square_clips(num_seqs=1, length=3)
    losses = model.train()(clips, targets)
    assert torch.isfinite(losses["loss"])
    losses["loss"].backward()
    # the 4-D mask reaches the HF model: later objects and IDs leave earlier logits alone
    model.eval()
    p = random_problem(cfg.lm_dim, k=cfg.num_id_vocabulary)
    with torch.no_grad():
        base, _ = model.id_logits([p])
        q = dataclasses.replace(p, objects=p.objects.clone())
        q.objects[2:] += 5.0
        other, _ = model.id_logits([q])
    assert torch.allclose(other[0, :2], base[0, :2], atol=1e-4)
    assert not torch.allclose(other[0, 2:], base[0, 2:], atol=1e-4)
    with pytest.raises(PstrackError, match="local folder"):
        build_armot(tiny_config(lm_path=str(tmp_path / "missing")))


def test_the_sequence_loop_hands_the_frame_tokens_to_the_tracker():
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.track.base import Tracker, Tracks
    from pstrack.track.sequence import track_sequence

    class Detector:
        def detect_frames(self, frames):
            return [{"boxes": np.zeros((1, 4), np.float32), "scores": np.ones(1, np.float32),
                     "embeddings": np.zeros((1, 3), np.float32), "frame_tokens": np.full((2, 3), i, np.float32)}
                    for i, _ in enumerate(frames)]

    class Recorder(Tracker):
        def reset(self):
            self.seen = []

        def update(self, detections):
            self.seen.append(detections.frame_tokens)
            return Tracks.empty()

    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(Path(tmp), num_seqs=1, num_frames=3, num_objects=1, width=64, height=48, seed=0)
        rec = Recorder()
        track_sequence(Detector(), rec, find_sequences(tmp)[0], batch_size=1)
    assert len(rec.seen) == 3 and all(t is not None and t.shape == (2, 3) for t in rec.seen)


def test_id_channels_keep_the_slot_apart_from_the_token_features():
    model = build_armot(tiny_config())
    c, d = model.cfg.id_channels, model.cfg.lm_dim
    assert 0 < c < d                                    # the tiny config concatenates
    problem = random_problem(d)
    base = model.embed(assemble([problem], d, "cpu", torch.float32))
    other_slots = dataclasses.replace(problem, memory_slots=(problem.memory_slots + 1) % 8,
                                      id_inputs=(problem.id_inputs + 1) % 8)
    moved = model.embed(assemble([other_slots], d, "cpu", torch.float32))
    other_features = dataclasses.replace(problem, memory=problem.memory + 1.0, objects=problem.objects - 1.0)
    shifted = model.embed(assemble([other_features], d, "cpu", torch.float32))
    assert torch.equal(base[..., :d - c], moved[..., :d - c])          # slots live on the last c only
    assert not torch.equal(base[..., d - c:], moved[..., d - c:])
    assert torch.equal(base[..., d - c:], shifted[..., d - c:])         # features on the first d - c only
    assert not torch.equal(base[..., :d - c], shifted[..., :d - c])
    logits, _ = model.id_logits([problem])
    assert logits.shape == (1, len(problem.objects), 9)


def test_a_motip_detector_loads_into_the_armot_arm(tmp_path):
    from pstrack.model.armot import load_detector_weights
    from pstrack.model.armot.armot import detector_names
    from pstrack.model.motip import build_motip, load_motip_config

    torch.manual_seed(0)
    motip = build_motip(load_motip_config(ROOT / "configs" / "motip_tiny.yaml"))
    torch.save({"model": motip.state_dict()}, tmp_path / "motip.pt")
    armot = build_armot(tiny_config())
    lm_before = {k: v.clone() for k, v in armot.state_dict().items() if k.startswith("lm.")}
    assert load_detector_weights(armot, tmp_path / "motip.pt") == len(detector_names(armot)) > 100
    own, theirs = armot.state_dict(), motip.state_dict()
    assert all(torch.equal(own[k], theirs[k]) for k in detector_names(armot))
    assert all(torch.equal(own[k], v) for k, v in lm_before.items())
    small = build_armot(tiny_config(d_model=32))
    with pytest.raises(PstrackError, match="motip.pt"):
        load_detector_weights(small, tmp_path / "motip.pt")
