"""PointDetector: config checks, train / eval contracts, targets, decoding, weight loading,
bf16 autocast and a tiny overfit."""

import pytest
import torch
import torchvision
from torchvision.ops import box_iou

from pstrack.errors import PstrackError
from pstrack.model.backbone import ResNetBackbone, load_pretrained
from pstrack.model.decode import decode_detections
from pstrack.model.detector import DetectorConfig, PointDetector, load_detector

TINY = dict(head_channels=16, embed_dim=8, num_ids=4)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _scene(h=64, w=96):
    """Two images with two coloured rectangles each; points off the box centres."""
    boxes = [torch.tensor([[10.0, 8, 34, 50], [60, 12, 90, 44]]),
             torch.tensor([[30.0, 20, 54, 60], [64, 4, 92, 30]])]
    colours = torch.tensor([[0.9, 0.2, 0.2], [0.2, 0.9, 0.2], [0.2, 0.2, 0.9], [0.9, 0.9, 0.2]])
    images = torch.full((2, 3, h, w), 0.1)
    targets = []
    for i, b in enumerate(boxes):
        for j, (x1, y1, x2, y2) in enumerate(b.long().tolist()):
            images[i, :, y1:y2, x1:x2] = colours[2 * i + j][:, None, None]
        points = (b[:, :2] + b[:, 2:]) / 2 + torch.tensor([[3.0, -2.0], [-2.0, 4.0]])
        targets.append({"points": points, "ids": torch.tensor([2 * i, 2 * i + 1]), "boxes": b,
                        "box_scores": torch.tensor([0.9, 0.6])})
    return images, targets, boxes


def test_config_rejects_bad_values_and_accepts_lists():
    for bad in (dict(backbone="vgg"), dict(pewa_levels=("layer5",)), dict(pewa_mask="x"),
                dict(pewa_p=1.5), dict(box_loss="iou"), dict(ugl_eps=0.0)):
        with pytest.raises(PstrackError):
            DetectorConfig(**bad)
    cfg = DetectorConfig(pewa_levels=["layer3"])          # YAML gives lists
    assert cfg.pewa_levels == ("layer3",)


def test_train_losses_and_eval_detections():
    torch.manual_seed(0)
    images, targets, _ = _scene()
    model = PointDetector(DetectorConfig(**TINY, max_detections=20, score_threshold=0.0))
    model.train()
    losses = model(images, targets)
    assert set(losses) == {"loss", "loss_cls", "loss_reg", "loss_id"}
    assert all(v.dim() == 0 and v.dtype == torch.float32 and torch.isfinite(v)
               for v in losses.values())
    cfg = model.cfg
    total = cfg.lambda_reg * losses["loss_reg"] + cfg.lambda_cls * losses["loss_cls"] \
        + cfg.lambda_id * losses["loss_id"]
    assert losses["loss"].item() == pytest.approx(total.item(), rel=1e-6)
    losses["loss"].backward()
    assert model.heads.box[0].weight.grad is not None
    model.eval()
    with torch.no_grad():
        dets = model(images)
    assert len(dets) == 2
    for d in dets:
        assert d["boxes"].shape == (20, 4) and d["scores"].shape == (20,)
        assert d["embeddings"].shape == (20, 8)
        assert torch.allclose(d["embeddings"].norm(dim=1), torch.ones(20), atol=1e-5)
        assert (d["boxes"][:, 2:] >= d["boxes"][:, :2]).all()
        assert d["boxes"][:, 0::2].max() <= 96 and d["boxes"][:, 1::2].max() <= 64
        assert (d["scores"][:-1] >= d["scores"][1:]).all()


def test_bad_inputs():
    model = PointDetector(DetectorConfig(**TINY))
    images, targets, _ = _scene()
    with pytest.raises(PstrackError, match="multiples of 32"):
        model.eval()(torch.rand(1, 3, 60, 96))
    with pytest.raises(PstrackError, match="float"):
        model.eval()(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    model.train()
    with pytest.raises(PstrackError, match="needs targets"):
        model(images)
    bad = [dict(targets[0], ids=torch.tensor([0, 9])), targets[1]]
    with pytest.raises(PstrackError, match="num_ids"):
        model(images, bad)
    bad = [dict(targets[0], boxes=torch.zeros(3, 4)), targets[1]]
    with pytest.raises(PstrackError, match="'boxes' has 3 rows for 2 points"):
        model(images, bad)


def test_failed_box_keeps_heatmap_target_but_no_regression():
    torch.manual_seed(1)
    images, targets, _ = _scene()
    model = PointDetector(DetectorConfig(**TINY, use_pewa=False)).train()
    with torch.no_grad():
        out = model.forward_dense(images)

    def with_second_box(box, score):
        t0 = dict(targets[0], boxes=torch.stack([targets[0]["boxes"][0], box]),
                  box_scores=torch.tensor([0.9, score]))
        return model.losses(out, [t0, targets[1]])

    a = with_second_box(torch.tensor([0.0, 0.0, 5.0, 5.0]), 0.0)
    b = with_second_box(torch.tensor([20.0, 20.0, 90.0, 60.0]), -1.0)
    assert a["loss_reg"].item() == pytest.approx(b["loss_reg"].item())   # its box is not used
    assert a["loss_cls"].item() == pytest.approx(b["loss_cls"].item())   # fallback radius
    c = with_second_box(torch.tensor([20.0, 20.0, 90.0, 60.0]), 0.5)
    assert c["loss_reg"].item() != pytest.approx(b["loss_reg"].item())
    # without the point at all the heat-map target (and loss) changes
    drop = [dict(points=targets[0]["points"][:1], ids=targets[0]["ids"][:1],
                 boxes=targets[0]["boxes"][:1], box_scores=torch.tensor([0.9])), targets[1]]
    assert model.losses(out, drop)["loss_cls"].item() != pytest.approx(a["loss_cls"].item())


def test_targets_optional_keys_and_empty_frames():
    torch.manual_seed(2)
    images, targets, _ = _scene()
    model = PointDetector(DetectorConfig(**TINY)).train()
    only_points = [{"points": t["points"]} for t in targets]
    losses = model(images, only_points)
    assert losses["loss_reg"].item() == 0.0 and losses["loss_id"].item() == 0.0
    assert losses["loss_cls"].item() > 0
    empty = [{"points": torch.zeros(0, 2), "ids": torch.zeros(0, dtype=torch.long),
              "boxes": torch.zeros(0, 4), "box_scores": torch.zeros(0)}] * 2
    losses = model(images, empty)
    assert all(torch.isfinite(v) for v in losses.values())
    losses["loss"].backward()


@pytest.mark.parametrize("kind", ["ugl", "l1", "giou"])
def test_box_losses_run(kind):
    torch.manual_seed(3)
    images, targets, _ = _scene()
    model = PointDetector(DetectorConfig(**TINY, box_loss=kind, use_pewa=False)).train()
    losses = model(images[:, :, :32, :64], targets)
    assert torch.isfinite(losses["loss_reg"]) and losses["loss_reg"].item() != 0.0


def test_decode_by_hand():
    # one peak at cell (row 3, col 5) of a stride-4 map: centre (5.5*4, 3.5*4) = (22, 14);
    # ltrb (2, 4, 6, 8) px -> box (20, 10, 28, 22); a lower non-peak neighbour is suppressed
    logits = torch.full((1, 1, 8, 10), -10.0)
    logits[0, 0, 3, 5] = 2.0
    logits[0, 0, 3, 6] = 1.0
    logits[0, 0, 6, 1] = 0.0                                   # second peak, score 0.5
    ltrb = torch.zeros(1, 4, 8, 10)
    ltrb[0, :, 3, 5] = torch.tensor([2.0, 4.0, 6.0, 8.0])
    ltrb[0, :, 6, 1] = torch.tensor([100.0, 1.0, 1.0, 100.0])  # clipped to the image
    emb = torch.zeros(1, 3, 8, 10)
    emb[0, :, 3, 5] = torch.tensor([3.0, 0.0, 4.0])
    det = decode_detections(logits, ltrb, emb, 4, (32, 40), k=5, threshold=0.3)[0]
    assert det["scores"].tolist() == pytest.approx([torch.sigmoid(torch.tensor(2.0)).item(), 0.5])
    assert det["boxes"][0].tolist() == [20.0, 10.0, 28.0, 22.0]
    # second: centre (6, 26) -> (6-100, 26-1, 6+1, 26+100) clipped to (0, 25, 7, 32)
    assert det["boxes"][1].tolist() == [0.0, 25.0, 7.0, 32.0]
    assert det["embeddings"][0].tolist() == pytest.approx([0.6, 0.0, 0.8])


def _same_backbone(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return all(torch.equal(sa[k], sb[k]) for k in sa if not k.endswith("num_batches_tracked"))


def test_load_backbone_from_saved_state_dicts(tmp_path):
    torch.manual_seed(4)
    source = ResNetBackbone("resnet18")
    with torch.no_grad():                      # non-default BN stats, to see they load too
        source.bn1.running_mean.uniform_()
    torch.save(source.state_dict(), tmp_path / "backbone.pt")
    model = PointDetector(DetectorConfig(**TINY, pretrained=str(tmp_path / "backbone.pt")))
    assert _same_backbone(model.backbone, source)
    assert model.cfg.pretrained and type(model.backbone.bn1).__name__ == "FrozenBatchNorm2d"
    # a full detector state dict, inside a checkpoint dict
    torch.save({"model": model.state_dict(), "epoch": 3}, tmp_path / "ckpt.pt")
    again = PointDetector(DetectorConfig(**TINY, pretrained=str(tmp_path / "ckpt.pt"),
                                         frozen_bn=False))
    assert _same_backbone(again.backbone, source)
    # torchvision's own ResNet state dict (with its fc classifier)
    tv = torchvision.models.resnet18(weights=None)
    torch.save(tv.state_dict(), tmp_path / "tv.pt")
    load_pretrained(again.backbone, tmp_path / "tv.pt")
    assert torch.equal(again.backbone.conv1.weight, tv.conv1.weight)


def test_load_backbone_errors_name_the_file(tmp_path):
    missing = tmp_path / "nothere.pt"
    with pytest.raises(PstrackError, match="nothere.pt"):
        PointDetector(DetectorConfig(**TINY, pretrained=str(missing)))
    garbage = tmp_path / "garbage.pt"
    garbage.write_text("not a checkpoint")
    with pytest.raises(PstrackError, match="garbage.pt"):
        load_pretrained(ResNetBackbone("resnet18"), garbage)
    torch.save({"head.weight": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(PstrackError, match="other.pt.*no resnet18 backbone weights"):
        load_pretrained(ResNetBackbone("resnet18"), tmp_path / "other.pt")
    good = ResNetBackbone("resnet18").state_dict()
    extra = dict(good, **{"layer1.2.conv1.weight": torch.zeros(64, 64, 3, 3)})  # a resnet34 key
    torch.save(extra, tmp_path / "r34.pt")
    with pytest.raises(PstrackError, match="r34.pt.*does not have"):
        load_pretrained(ResNetBackbone("resnet18"), tmp_path / "r34.pt")
    torch.save({k: v for k, v in good.items() if k != "layer4.1.conv2.weight"},
               tmp_path / "short.pt")
    with pytest.raises(PstrackError, match="short.pt.*missing"):
        load_pretrained(ResNetBackbone("resnet18"), tmp_path / "short.pt")
    torch.save(dict(good, **{"conv1.weight": torch.zeros(64, 3, 5, 5)}), tmp_path / "shape.pt")
    with pytest.raises(PstrackError, match="shape.pt.*shapes"):
        load_pretrained(ResNetBackbone("resnet18"), tmp_path / "shape.pt")


def test_torchvision_weights_through_the_hub_cache(tmp_path):
    # torchvision's weights API reads the torch hub cache before it would download
    torch.manual_seed(5)
    tv = torchvision.models.resnet18(weights=None)
    url = torchvision.models.ResNet18_Weights.DEFAULT.url
    (tmp_path / "checkpoints").mkdir()
    torch.save(tv.state_dict(), tmp_path / "checkpoints" / url.rsplit("/", 1)[1])
    old = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path))
    try:
        model = PointDetector(DetectorConfig(**TINY, pretrained="torchvision"))
    finally:
        torch.hub.set_dir(old)
    assert torch.equal(model.backbone.layer4[1].conv2.weight, tv.layer4[1].conv2.weight)


def test_full_model_round_trip(tmp_path):
    torch.manual_seed(6)
    cfg = DetectorConfig(**TINY)
    model = PointDetector(cfg).eval()
    torch.save(model.state_dict(), tmp_path / "m.pt")
    loaded = load_detector(cfg, tmp_path / "m.pt").eval()
    no_pewa = load_detector(DetectorConfig(**TINY, use_pewa=False), tmp_path / "m.pt").eval()
    images = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        a, b, c = model(images)[0], loaded(images)[0], no_pewa(images)[0]
    assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["boxes"], c["boxes"])
    with pytest.raises(PstrackError, match="m.pt"):
        load_detector(DetectorConfig(head_channels=32, embed_dim=8, num_ids=4), tmp_path / "m.pt")


def test_bf16_autocast_train_and_eval():
    torch.manual_seed(7)
    images, targets, _ = _scene()
    model = PointDetector(DetectorConfig(**TINY, pewa_mask="subband")).train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        losses = model(images, targets)
    assert model.pewa_applied
    assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in losses.values())
    losses["loss"].backward()
    assert torch.isfinite(model.pewa["layer3"].phi[0].weight.grad).all()
    model.eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        dets = model(images)
    assert dets[0]["boxes"].dtype == torch.float32 and torch.isfinite(dets[0]["boxes"]).all()


def test_tiny_overfit():
    torch.manual_seed(8)
    images, targets, gt = _scene()
    model = PointDetector(DetectorConfig(head_channels=32, embed_dim=16, num_ids=4))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    history = []
    for _ in range(20):
        losses = model(images, targets)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        history.append({k: v.item() for k, v in losses.items()})
    assert history[-1]["loss"] < 0.5 * history[0]["loss"]
    assert history[-1]["loss_cls"] < 0.2 * history[0]["loss_cls"]
    assert history[-1]["loss_id"] < history[0]["loss_id"]
    model.eval()                                 # PEWA off: point-free inference
    with torch.no_grad():
        dets = model(images)
    for d, boxes in zip(dets, gt):
        best = box_iou(boxes, d["boxes"][:2]).max(dim=1).values
        assert (best > 0.6).all(), best
