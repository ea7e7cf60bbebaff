"""Segmenters: GrabCut (colour and motion paths, negatives) and the SAM / SAM2 prompt
plumbing with tiny randomly initialised models built from the packages' own classes."""

from __future__ import annotations

import numpy as np
import pytest

from pstrack.boxes import iou_pairs
from pstrack.errors import PstrackError
from pstrack.pseudo.segmenters import build_segmenter
from pstrack.pseudo.segmenters.base import Prompt, component_at, mask_box
from pstrack.pseudo.segmenters.grabcut import GrabCutSegmenter


def scene(h=120, w=200, seed=0):
    rng = np.random.default_rng(seed)
    bg = rng.normal(110, 10, (h, w, 3)).clip(0, 255).astype(np.uint8)
    img = bg.copy()
    img[30:90, 40:70] = (220, 30, 30)          # object A, 30 x 60
    img[35:95, 70:100] = (30, 40, 210)         # object B touching A on the right
    return img, bg


def test_mask_box_and_component():
    m = np.zeros((10, 10), bool)
    m[2:4, 3:6] = True
    m[7:9, 7:9] = True
    np.testing.assert_allclose(mask_box(m, (100, 50)), [103, 52, 109, 59])   # both parts
    assert mask_box(np.zeros((3, 3), bool)) is None
    c = component_at(m, (8, 8))
    assert c.sum() == 4 and c[7, 7]
    assert component_at(m, (0, 0)).sum() == 6        # nearest component when off the mask


def test_grabcut_colour_path_finds_the_object_and_is_deterministic():
    img, _ = scene()
    seg = GrabCutSegmenter(iterations=3)
    prompt = Prompt([55, 60], box=[35, 25, 75, 95])
    r1, r2 = seg.segment(img, [prompt]), seg.segment(img, [prompt])
    assert iou_pairs(r1[0].box[None], np.array([[40, 30, 70, 90]]))[0] > 0.8
    np.testing.assert_array_equal(r1[0].box, r2[0].box)
    assert 0 <= r1[0].score <= 1
    assert r1[0].mask.shape == (r1[0].mask.shape[0], r1[0].mask.shape[1])


def test_grabcut_motion_path_and_negative_split():
    img, bg = scene()
    seg = GrabCutSegmenter()
    seg.set_background(bg.astype(np.float32))
    region = [30, 20, 110, 100]
    merged = seg.segment(img, [Prompt([55, 60], box=region)])[0]
    # without negative the two touching objects merge into one motion blob
    assert merged.box[2] > 90
    split = seg.segment(img, [Prompt([55, 60], negatives=[[85, 65]], box=region)])[0]
    assert iou_pairs(split.box[None], np.array([[40, 30, 70, 90]]))[0] > 0.75
    assert 0 < split.score <= 1


def test_grabcut_negative_never_erases_the_positive_point():
    img, bg = scene()
    seg = GrabCutSegmenter()
    seg.set_background(bg.astype(np.float32))
    r = seg.segment(img, [Prompt([55, 60], negatives=[[56, 61]])])[0]     # neighbour's point on A
    assert r.box is not None and r.box[0] <= 55 <= r.box[2]


def test_grabcut_hard_box_bounds_the_mask():
    img, bg = scene()
    seg = GrabCutSegmenter(box_mode="hard")
    seg.set_background(bg.astype(np.float32))
    r = seg.segment(img, [Prompt([55, 60], box=[45, 40, 65, 80])])[0]
    assert r.box[0] >= 44 and r.box[2] <= 66 and r.box[1] >= 39 and r.box[3] <= 81


def test_build_segmenter_errors():
    with pytest.raises(PstrackError, match="checkpoint"):
        build_segmenter("sam")
    with pytest.raises(PstrackError, match="not found"):
        build_segmenter("sam2", checkpoint="/nonexistent/sam2.1_hiera_tiny.pt")
    with pytest.raises(PstrackError, match="unknown segmenter"):
        build_segmenter("sam9")


# -- SAM / SAM2 with tiny models ---------------------------------------------------------
def tiny_sam():
    import torch
    from segment_anything.modeling import (
        ImageEncoderViT,
        MaskDecoder,
        PromptEncoder,
        Sam,
        TwoWayTransformer,
    )

    torch.manual_seed(0)
    d = 32
    return Sam(image_encoder=ImageEncoderViT(img_size=64, patch_size=16, embed_dim=16, depth=1, num_heads=2,
                                             out_chans=d, window_size=0, global_attn_indexes=()),
               prompt_encoder=PromptEncoder(embed_dim=d, image_embedding_size=(4, 4), input_image_size=(64, 64),
                                            mask_in_chans=4),
               mask_decoder=MaskDecoder(num_multimask_outputs=3,
                                        transformer=TwoWayTransformer(depth=1, embedding_dim=d, mlp_dim=32, num_heads=2),
                                        transformer_dim=d, iou_head_depth=1, iou_head_hidden_dim=16))


def tiny_sam2():
    import torch
    from sam2.modeling.backbones.hieradet import Hiera
    from sam2.modeling.backbones.image_encoder import FpnNeck, ImageEncoder
    from sam2.modeling.memory_attention import MemoryAttention, MemoryAttentionLayer
    from sam2.modeling.memory_encoder import (
        CXBlock,
        Fuser,
        MaskDownSampler,
        MemoryEncoder,
    )
    from sam2.modeling.position_encoding import PositionEmbeddingSine
    from sam2.modeling.sam.transformer import RoPEAttention
    from sam2.modeling.sam2_base import SAM2Base

    torch.manual_seed(0)
    d = 32
    trunk = Hiera(embed_dim=8, num_heads=1, stages=(1, 1, 1, 1), global_att_blocks=(),
                  window_pos_embed_bkg_spatial_size=(4, 4), window_spec=(4, 4, 4, 2))
    neck = FpnNeck(position_encoding=PositionEmbeddingSine(num_pos_feats=d), d_model=d,
                   backbone_channel_list=trunk.channel_list, fpn_top_down_levels=[2, 3], fpn_interp_model="nearest")

    def attn(**kw):
        return RoPEAttention(embedding_dim=d, num_heads=1, downsample_rate=1, dropout=0.0, feat_sizes=(4, 4), **kw)

    layer = MemoryAttentionLayer(activation="relu", cross_attention=attn(rope_k_repeat=True, kv_in_dim=16), d_model=d,
                                 dim_feedforward=32, dropout=0.0, pos_enc_at_attn=False,
                                 pos_enc_at_cross_attn_keys=True, pos_enc_at_cross_attn_queries=False,
                                 self_attention=attn())
    mem_enc = MemoryEncoder(out_dim=16, mask_downsampler=MaskDownSampler(kernel_size=3, stride=2, padding=1,
                                                                        total_stride=16, embed_dim=d),
                            fuser=Fuser(CXBlock(dim=d, kernel_size=3, padding=1), num_layers=1),
                            position_encoding=PositionEmbeddingSine(num_pos_feats=16), in_dim=d)
    return SAM2Base(image_encoder=ImageEncoder(trunk=trunk, neck=neck, scalp=1),
                    memory_attention=MemoryAttention(d_model=d, pos_enc_at_input=True, layer=layer, num_layers=1),
                    memory_encoder=mem_enc, image_size=64, use_high_res_features_in_sam=True,
                    multimask_output_in_sam=True, iou_prediction_use_sigmoid=True)


def spy(module, store):
    """Record the keyword/positional inputs of every forward of ``module``."""
    original = module.forward

    def wrapped(*args, **kwargs):
        store.append((args, kwargs))
        return original(*args, **kwargs)
    module.forward = wrapped


IMG = (np.random.default_rng(1).random((48, 80, 3)) * 255).astype(np.uint8)   # H=48, W=80
PROMPTS = [Prompt([10, 12], [[20, 20]], [2, 4, 30, 40]),
           Prompt([50, 30]),
           Prompt([60, 20], [[55, 25], [70, 10]])]


def test_sam_prompt_plumbing_with_a_tiny_model():
    pytest.importorskip("segment_anything")
    from pstrack.pseudo.segmenters.sam import SamSegmenter

    seg = SamSegmenter(tiny_sam())
    enc, prm = [], []
    spy(seg.predictor.model.image_encoder, enc)
    spy(seg.predictor.model.prompt_encoder, prm)
    res = seg.segment(IMG, PROMPTS)
    assert len(enc) == 1                       # one embedding for the frame
    assert len(prm) == 2                       # one batched call with boxes, one without
    # ResizeLongestSide(64) of an 80 x 48 frame: 64 x 38 (rounded), so per-axis scales
    scale = np.array([64 / 80, 38 / 48])
    (pts_box, labels_box), boxes = prm[0][1]["points"], prm[0][1]["boxes"]
    np.testing.assert_allclose(pts_box[0].numpy(), np.array([[10, 12], [20, 20]]) * scale, atol=1e-4)
    np.testing.assert_array_equal(labels_box.numpy(), [[1, 0]])
    np.testing.assert_allclose(boxes.numpy(), np.array([[2, 4, 30, 40]]) * np.tile(scale, 2), atol=1e-4)  # xyxy
    pts_nb, labels_nb = prm[1][1]["points"]
    assert pts_nb.shape == (2, 3, 2)           # two objects, padded to 1 + 2 points
    np.testing.assert_array_equal(labels_nb.numpy(), [[1, -1, -1], [1, 0, 0]])
    np.testing.assert_allclose(pts_nb[1].numpy(), np.array([[60, 20], [55, 25], [70, 10]]) * scale, atol=1e-4)
    assert len(res) == 3
    for r in res:
        assert r.mask is None or r.mask.shape == (48, 80)
        assert 0 <= r.score <= 1


def test_sam2_prompt_plumbing_with_a_tiny_model():
    pytest.importorskip("sam2")
    from pstrack.pseudo.segmenters.sam2 import Sam2Segmenter

    seg = Sam2Segmenter(tiny_sam2())
    enc, prm = [], []
    spy(seg.predictor.model.image_encoder, enc)
    spy(seg.predictor.model.sam_prompt_encoder, prm)
    res = seg.segment(IMG, PROMPTS)
    assert len(enc) == 1 and len(prm) == 1     # one embedding, one batched call
    coords, labels = prm[0][1]["points"]
    assert prm[0][1]["boxes"] is None
    assert coords.shape == (3, 5, 2)           # 2 box corners + 1 positive + 2 negatives
    np.testing.assert_array_equal(labels.numpy(), [[2, 3, 1, 0, -1], [-1, -1, 1, -1, -1], [-1, -1, 1, 0, 0]])
    sx, sy = 64 / 80, 64 / 48                  # sam2 normalises by W and H, then to 64 x 64
    np.testing.assert_allclose(coords[0, :3].numpy(),
                               np.array([[2 * sx, 4 * sy], [30 * sx, 40 * sy], [10 * sx, 12 * sy]]), atol=1e-3)
    assert len(res) == 3 and all(r.mask is None or r.mask.shape == (48, 80) for r in res)


def test_mask_choice_uses_the_score_and_the_prior():
    import torch

    from pstrack.pseudo.segmenters.sam_common import choose_masks

    masks = torch.zeros((2, 3, 20, 20), dtype=torch.bool)
    masks[:, 0, 0:10, 0:10] = True            # candidate 0: top-left
    masks[:, 1, 5:20, 5:20] = True            # candidate 1: bottom-right
    scores = torch.tensor([[0.9, 0.7, 0.99], [0.9, 0.7, 0.99]])   # candidate 2 empty
    prompts = [Prompt([7, 7]), Prompt([7, 7], box=[5, 5, 20, 20])]
    r = choose_masks(masks, scores, prompts, prior_weight=1.0)
    np.testing.assert_allclose(r[0].box, [0, 0, 10, 10])          # best score (empty never wins)
    np.testing.assert_allclose(r[1].box, [5, 5, 20, 20])          # the prior decides
    assert r[0].score == pytest.approx(0.9) and r[1].score == pytest.approx(0.7)
    none = choose_masks(torch.zeros((1, 3, 4, 4), dtype=torch.bool), scores[:1], prompts[:1])
    assert none[0].box is None and none[0].score == 0
