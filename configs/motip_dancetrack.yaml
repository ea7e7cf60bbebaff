# MOTIP + PS-Track at the paper's size for DanceTrack on a GPU (appendix A):
# ResNet-50 (ImageNet weights), Deformable DETR with 6 + 6 layers and 300 queries, MOTIP's
# ID decoder; AdamW 1e-4 (backbone 1e-5), weight decay 5e-4, 1-epoch warm-up, gradient
# clipping 0.1, 10 epochs with the rate divided by 10 at epochs 6 and 9, 30-frame clips of
# which 4 frames run the detector with gradients. Short side 800 px, long side up to 1440.
# Top level: the `pstrack train` schedule; `model:` the MotipConfig fields.
arch: motip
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
  id_dim: 256
  id_layers: 6
  id_head_dim: 32
  id_ffn_ratio: 2
  rel_pe_length: 30
  id_groups: 6
  traj_occlusion_p: 0.5
  traj_switch_p: 0.5
  id_aux_loss: true
  clip_length: 30
  clip_max_interval: 4
  grad_frames: 4
  det_thresh: 0.3
  newborn_thresh: 0.6
  id_thresh: 0.2
  miss_tolerance: 30
  assignment: object-max
