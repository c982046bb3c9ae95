# Ablation w/ OR (Table 2, row 2): occlusion-aware internal refinement only, no HI cross-attention.
base: ../full.yaml

run:
  name: w_or

model:
  spatial:
    name: or_only
    heads: 8
    ffn_ratio: 4.0
