# AR-MOT arm trained with PS-Track at a size that trains on a CPU in minutes (tests, bench).
# Top level: the `pstrack train` schedule; `model:` the ArmotConfig fields
# (src/pstrack/model/armot/config.py; the detector part is the MOTIP arm's).
arch: armot
labels: points
input_size: [128, 160]
augment: true
epochs: 4
batch_size: 2          # clips per step
lr: 1.0e-3              # from scratch at tiny size: faster than the paper's 1e-4
backbone_lr_mult: 0.1
weight_decay: 5.0e-4
warmup: 0.05
lr_drops: [0.6, 0.9]
lr_gamma: 0.1
grad_clip: 1.0
model:
  backbone: resnet18
  pretrained: null
  d_model: 64           # the MOTIP tiny arm's (configs/motip_tiny.yaml): the same detector, so its weights load here
  nheads: 4
  enc_layers: 1
  dec_layers: 2
  dim_feedforward: 64
  dropout: 0.0
  n_points: 2
  num_feature_levels: 4
  num_queries: 20
  aux_loss: true
  msda_impl: auto
  use_pewa: true
  pewa_levels: [layer2, layer3, layer4]
  box_loss: ugl
  lambda_giou: 0.4      # + GIoU weighted by S_joint beside UGL (points mode), as configs/motip_tiny.yaml
  lambda_reg: 5.0
  lambda_cls: 2.0
  lambda_id: 1.0
  num_id_vocabulary: 8
  rel_pe_length: 9
  id_groups: 8           # random slot labellings per clip and step (2: ID loss still at chance after 50 steps of tests/test_armot_schedule.py's clips, 8: 1.15 against ln 9 = 2.20)
  traj_occlusion_p: 0.2
  traj_switch_p: 0.2
  clip_length: 4
  clip_max_interval: 2
  grad_frames: 0
  det_thresh: 0.3
  newborn_thresh: 0.6
  id_thresh: 0.2
  miss_tolerance: 8
  # AR-MOT parts (defaults of paper/AR-MOT-NOTES.md, shrunk)
  image_grid: 4
  box_frequencies: 4
  raa: true
  raa_roi_size: 2
  memory_frames: 4
  fuse_decay: 0.9
  lm_path: null
  lm_dim: 64
  id_channels: 32        # token features on 32 channels, the slot embedding alone on the other 32 (the MOTIP arm's concatenation); summed over all 64: ID loss 1.86 after those 50 steps
  lm_layers: 2
  lm_heads: 4
  lm_ffn_ratio: 2
  lm_dropout: 0.0
  freeze_detector: false
  object_order: score
