# Ablation w/o RoPE (Table 3, row 2): absolute positional embedding + sliding-window inference.
base: ../full.yaml

run:
  name: wo_rope

model:
  temporal:
    name: ape_sliding
    layers: 12
    heads: 8
    ffn_ratio: 4.0
    window: 64
