seed: 3
paths:
  behave: data/behave
  split: split.json
  body_models: data/body_models
  dinov3: checkpoints/dinov3-vitl16-pretrain-lvd1689m
  gvhmr: data/behave/gvhmr
  data: /work/sw128/data
  synthetic: /work/sw128/data/synthetic
run:
  root: runs
  name: demo
  dir: runs/sweeps/ablations-128/wo_fg/seed=3
body_model:
  name: smplh
  model_dir: /work/sw128/data/synthetic/body_models
  genders:
  - male
  - female
  - neutral
  num_betas: 10
data:
  name: synthetic
  root: /work/sw128/data/synthetic
  sequences: 64
  world:
    walk_m:
    - 0
    - 0
  frames: 90
  width: 320
  height: 240
  batch_size: 4
  num_workers: 0
  memory_cache_mb: 1536
  pose_in_loader: true
  clip_len: 16
  object_tokens: 64
  train_clips_per_epoch: 64
  val_sequences: 2
  val_max_frames: 45
  crop:
    mode: interaction
    size: 128
    margin: 1.2
  human_prior:
    name: oracle
    body_rot_deg: 5.0
    root_rot_deg: 3.0
    transl_m: 0.02
    depth_m: 0.08
    betas: 0.3
    smoothness: 8.0
model:
  dim: 128
  n_human_tokens: 431
  use_global_token: false
  backbone:
    name: standin_vit
    patch_size: 8
    width: 96
    depth: 2
    heads: 4
  spatial:
    name: scat
    heads: 4
    ffn_ratio: 4.0
  temporal:
    name: rope_local
    layers: 2
    heads: 4
    ffn_ratio: 4.0
    window: 16
  frame_token_mask: 0.25
  encoder:
    init_noise_m: 0.03
    init_noise_deg: 5.0
loss:
  rot_h: 0.2
  betas_h: 0.2
  trans_h: 1.0
  rot_o: 0.2
  trans_o: 1.0
  verts_h: 1.0
  verts_o: 1.0
  joints: 1.0
  edge: 1.0
  rel_dist: 1.0
  vel_h: 0.5
  acc_h: 0.1
  reg_h: 1.0
  vel_o: 2.5
  acc_o: 0.5
  reg_o: 2.5
  init_o: 1.0
optim:
  lr: 0.001
  lr_min: 1.0e-05
  weight_decay: 0.01
  warmup_steps: 20
trainer:
  max_epochs: 30
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  ckpt_every_n_steps: 50
  check_val_every_n_epoch: 10
  log_every_n_steps: 5
eval:
  protocol: first_frame
  num_samples: 10000
logging:
  csv: true
  wandb:
    enabled: false
    mode: offline
