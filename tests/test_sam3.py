"""``--segmenter sam3``: SAM3's point/box-prompt model (the sam3 package's own classes, a
tiny randomly initialised one) behind pstrack's segmenter interface, and the official
checkpoint layout mapped onto it."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch

from pstrack.errors import PstrackError
from pstrack.pseudo.segmenters import Prompt, build_segmenter

needs_sam3 = pytest.mark.skipif(importlib.util.find_spec("sam3") is None,
                                reason="the sam3 package is not installed (pip install 'pstrack[sam3]')")
D, SIZE, PATCH = 32, 56, 14          # 4 x 4 tokens; feature maps 16, 8, 4


def tiny_sam3():
    """A Sam3TrackerPredictor with its backbone (ViT + dual neck), all parts tiny."""
    from sam3.model.decoder import (
        TransformerDecoderLayerv2,
        TransformerEncoderCrossAttention,
    )
    from sam3.model.memory import (
        CXBlock,
        SimpleFuser,
        SimpleMaskDownSampler,
        SimpleMaskEncoder,
    )
    from sam3.model.model_misc import TransformerWrapper
    from sam3.model.necks import Sam3DualViTDetNeck
    from sam3.model.position_encoding import PositionEmbeddingSine
    from sam3.model.sam3_tracking_predictor import Sam3TrackerPredictor
    from sam3.model.vitdet import ViT
    from sam3.model.vl_combiner import SAM3VLBackbone
    from sam3.sam.transformer import RoPEAttention

    torch.manual_seed(0)
    g = SIZE // PATCH
    vit = ViT(img_size=SIZE, pretrain_img_size=SIZE, patch_size=PATCH, embed_dim=16, depth=1, num_heads=2,
              mlp_ratio=2.0, global_att_blocks=(0,), rel_pos_blocks=(), use_rope=True, use_interp_rope=True,
              window_size=0, retain_cls_token=False, ln_pre=True, bias_patch_embed=False,
              use_act_checkpoint=False)
    neck = Sam3DualViTDetNeck(trunk=vit, position_encoding=PositionEmbeddingSine(num_pos_feats=D), d_model=D,
                              scale_factors=[4.0, 2.0, 1.0, 0.5], add_sam2_neck=True)

    def attn(**kw):
        return RoPEAttention(embedding_dim=D, num_heads=1, downsample_rate=1, dropout=0.0, feat_sizes=[g, g],
                             use_fa3=False, use_rope_real=False, **kw)

    layer = TransformerDecoderLayerv2(cross_attention_first=False, activation="relu", dim_feedforward=32,
                                      dropout=0.0, pos_enc_at_attn=False, pre_norm=True, self_attention=attn(),
                                      d_model=D, pos_enc_at_cross_attn_keys=True,
                                      pos_enc_at_cross_attn_queries=False,
                                      cross_attention=attn(kv_in_dim=16, rope_k_repeat=True))
    encoder = TransformerEncoderCrossAttention(remove_cross_attention_layers=[], batch_first=True, d_model=D,
                                               frozen=False, pos_enc_at_input=True, layer=layer, num_layers=1,
                                               use_act_checkpoint=False)
    memory = SimpleMaskEncoder(out_dim=16, position_encoding=PositionEmbeddingSine(num_pos_feats=16),
                               mask_downsampler=SimpleMaskDownSampler(kernel_size=3, stride=2, padding=1,
                                                                      interpol_size=[64, 64]),
                               fuser=SimpleFuser(layer=CXBlock(dim=D, kernel_size=3, padding=1,
                                                               layer_scale_init_value=1e-6, use_dwconv=True),
                                                 num_layers=1))
    return Sam3TrackerPredictor(image_size=SIZE, num_maskmem=2, backbone=SAM3VLBackbone(visual=neck, text=None, scalp=1),
                                backbone_stride=PATCH, transformer=TransformerWrapper(encoder=encoder, decoder=None,
                                                                                      d_model=D),
                                maskmem_backbone=memory, multimask_output_in_sam=True)


def spy(module, store):
    original = module.forward

    def wrapped(*args, **kwargs):
        store.append((args, kwargs))
        return original(*args, **kwargs)
    module.forward = wrapped


IMG = (np.random.default_rng(1).random((48, 80, 3)) * 255).astype(np.uint8)   # H=48, W=80
PROMPTS = [Prompt([10, 12], [[20, 20]], [2, 4, 30, 40]), Prompt([50, 30]), Prompt([60, 20], [[55, 25], [70, 10]])]


@pytest.fixture(scope="module")
def model():
    if importlib.util.find_spec("sam3") is None:
        pytest.skip("the sam3 package is not installed")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield tiny_sam3()
    torch.set_num_threads(n)


@needs_sam3
def test_sam3_prompt_plumbing_with_a_tiny_model(model):
    from pstrack.pseudo.segmenters.sam3 import Sam3Segmenter

    seg = Sam3Segmenter(model)
    assert seg.predictor._bb_feat_sizes == [(16, 16), (8, 8), (4, 4)]
    enc, prm = [], []
    embed = seg.predictor.model.backbone.forward_image
    seg.predictor.model.backbone.forward_image = lambda x: enc.append(tuple(x.shape)) or embed(x)
    spy(seg.predictor.model.sam_prompt_encoder, prm)
    res = seg.segment(IMG, PROMPTS)
    assert enc == [(1, 3, SIZE, SIZE)]          # one embedding for the frame, at the model's size
    assert len(prm) == 1                        # one batched call for the frame's objects
    coords, labels = prm[0][1]["points"]
    assert prm[0][1]["boxes"] is None
    assert coords.shape == (3, 5, 2)            # 2 box corners + 1 positive + 2 negatives
    np.testing.assert_array_equal(labels.numpy(), [[2, 3, 1, 0, -1], [-1, -1, 1, -1, -1], [-1, -1, 1, 0, 0]])
    sx, sy = SIZE / 80, SIZE / 48               # normalised by W and H, then to the model's size
    np.testing.assert_allclose(coords[0, :3].numpy(),
                               np.array([[2 * sx, 4 * sy], [30 * sx, 40 * sy], [10 * sx, 12 * sy]]), atol=1e-3)
    assert len(res) == 3
    for r in res:
        assert r.mask is None or r.mask.shape == (48, 80)
        assert 0 <= r.score <= 1
    again = seg.segment(IMG, PROMPTS)            # deterministic in eval mode
    assert [r.score for r in again] == [r.score for r in res]


@needs_sam3
def test_sam3_checkpoint_layout_and_errors(model, tmp_path):
    from pstrack.pseudo.segmenters.sam3 import sam3_state_dict

    state = model.state_dict()
    official = {("detector.backbone.vision_backbone." + k[len("backbone.vision_backbone."):]
                 if k.startswith("backbone.vision_backbone.") else "tracker." + k): v for k, v in state.items()}
    official["detector.transformer.decoder.bias"] = torch.zeros(1)     # detector parts it does not use
    mapped = sam3_state_dict({"model": official})
    assert set(mapped) == set(state)
    assert all(torch.equal(mapped[k], state[k]) for k in state)
    with pytest.raises(PstrackError, match="needs --checkpoint"):
        build_segmenter("sam3")
    with pytest.raises(PstrackError, match="checkpoint file not found"):
        build_segmenter("sam3", checkpoint=tmp_path / "sam3.pt")
    if not torch.cuda.is_available():
        torch.save({"model": official}, tmp_path / "sam3.pt")
        with pytest.raises(PstrackError, match="needs a CUDA GPU"):
            build_segmenter("sam3", checkpoint=tmp_path / "sam3.pt", device="cpu")


def test_ablations_table_s3_gets_a_sam3_row():
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "ablations.py"
    spec = importlib.util.spec_from_file_location("bench_ablations_s3", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    args = module.build_parser().parse_args(["--sam2-checkpoint", "a.pt", "--sam3-checkpoint", "sam3.pt"])
    rows = module.table_rows(args)["segmenter"]
    assert [label for label, _ in rows] == ["grabcut (default)", "sam2", "sam3"]
    assert rows[2][1].segmenter == "sam3" and rows[2][1].checkpoint == "sam3.pt"
