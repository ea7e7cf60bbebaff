# AR-MOT + PS-Track at the paper-size setting for DanceTrack on a GPU. The detector and the
# schedule are the MOTIP arm's (configs/motip_dancetrack.yaml: ResNet-50 with ImageNet
# weights, Deformable DETR 6 + 6 layers, 300 queries, AdamW 1e-4, 10 epochs, 30-frame
# clips with 4 frames under gradients, frames read on demand); the AR-MOT parts take the
# defaults of paper/AR-MOT-NOTES.md ([D]: K = 50 slots + <new>, image tokens <= 16x16 from
# C5, Region-Aware Alignment on, memory of T = 8 frames + EMA-0.9 fused tokens up to 30
# missed frames, a 6-layer width-512 8-head RoPE LM from scratch, history drop / slot swap
# p = 0.5). The detector trains with PS-Track's losses (no pretrained D-DETR exists here).
# Top level: the `pstrack train` schedule; `model:` the ArmotConfig fields.
arch: armot
labels: points
input_size: [800, 1440]
augment: true
cache_frames: false              # DanceTrack at 800 px would need ~140 GB of RAM cached
scale_range: [0.6, 1.0]          # short side 480..800 px
hflip_p: 0.5
epochs: 10
batch_size: 1                    # clips per GPU
lr: 1.0e-4
backbone_lr_mult: 0.1
weight_decay: 5.0e-4
warmup: 0.1                      # 1 of 10 epochs
lr_drops: [0.6, 0.9]             # after epochs 6 and 9
lr_gamma: 0.1
grad_clip: 0.1
amp: auto
model:
  backbone: resnet50
  pretrained: torchvision
  d_model: 256
  nheads: 8
  enc_layers: 6
  dec_layers: 6
  dim_feedforward: 1024
  dropout: 0.1
  n_points: 4
  num_feature_levels: 4
  num_queries: 300
  aux_loss: true
  msda_impl: auto
  use_pewa: true
  pewa_levels: [layer2, layer3, layer4]
  pewa_sigma: 3.0
  pewa_mask: channel
  pewa_p: 1.0
  box_loss: ugl
  ugl_eps: 0.1
  lambda_reg: 5.0
  lambda_cls: 2.0
  lambda_id: 1.0
  lambda_giou: 0.0
  num_id_vocabulary: 50
  rel_pe_length: 30
  id_groups: 2                   # slot labellings per clip (29 frame problems each)
  traj_occlusion_p: 0.5
  traj_switch_p: 0.5
  clip_length: 30
  clip_max_interval: 4
  grad_frames: 4
  det_thresh: 0.3
  newborn_thresh: 0.6
  id_thresh: 0.2
  miss_tolerance: 30
  # AR-MOT parts
  image_grid: 16
  box_frequencies: 16
  raa: true
  raa_roi_size: 2
  memory_frames: 8
  fuse_decay: 0.9
  lm_path: null                  # or a local Hugging Face causal LM folder (extra armot-hf)
  lm_dim: 512
  lm_layers: 6
  lm_heads: 8
  lm_ffn_ratio: 4
  lm_dropout: 0.0
  rope_base: 10000.0
  lora_r: 0                      # > 0 with lm_path: LoRA through peft
  freeze_detector: false
  object_order: score
