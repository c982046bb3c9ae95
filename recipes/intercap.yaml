# THO on InterCap (VisTracker split: test = sub09, sub10), SMPL-X ground truth.
#   THO_INTERCAP      InterCap root (RGBD_Images/, Res/, Data/calibration_*/, objs/)
#   THO_INTERCAP_GVHMR  folder of <sequence>/hmr4d_results.pt
base: full.yaml

paths:
  intercap: ${oc.env:THO_INTERCAP,data/intercap}
  gvhmr_intercap: ${oc.env:THO_INTERCAP_GVHMR,data/intercap/gvhmr}

run:
  name: intercap

body_model:
  name: smplx
  model_dir: ${paths.body_models}
  genders: [male, female, neutral]

data:
  name: intercap
  root: ${paths.intercap}
  batch_size: 2
  num_workers: 8
  clip_len: 64
  object_tokens: 64
  crop: {mode: interaction, size: 512, margin: 1.2}
  human_prior:
    name: gvhmr
    results_dir: ${paths.gvhmr_intercap}
