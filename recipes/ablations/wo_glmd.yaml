# Ablation w/o GLMD (Table 3, row 3): full input frames instead of interaction-centric crops.
base: ../full.yaml

run:
  name: wo_glmd

data:
  crop:
    mode: full_frame
