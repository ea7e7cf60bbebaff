# MOTIP arm trained with PS-Track at a size that trains on a CPU in minutes (tests, bench).
# Top level: the `pstrack train` schedule; `model:` the MotipConfig fields
# (src/pstrack/model/motip/config.py).
arch: motip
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
  d_model: 64           # chosen on the validation sequences of bench/motip_tiny.py (32: val HOTA box 0.319, points 0.237; 64: 0.376, 0.321)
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
  lambda_giou: 0.4      # + GIoU weighted by S_joint: chosen on the validation sequences of bench/motip_tiny.py
                        # (points val HOTA 0.354 -> 0.416, 0.341 -> 0.482 over 2 seeds); the paper's L_reg is UGL alone
  lambda_reg: 5.0
  lambda_cls: 2.0
  lambda_id: 1.0
  num_id_vocabulary: 8
  id_dim: 32
  id_layers: 2
  id_head_dim: 16
  id_ffn_ratio: 2
  rel_pe_length: 9
  id_groups: 2
  traj_occlusion_p: 0.2
  traj_switch_p: 0.2
  clip_length: 4
  clip_max_interval: 2
  grad_frames: 0
  det_thresh: 0.3
  newborn_thresh: 0.6
  id_thresh: 0.2
  miss_tolerance: 8
  assignment: object-max
