# Ablation w/o f^g (Table 3, row 4): no global context embedding in the motion token.
base: ../full.yaml

run:
  name: wo_fg

model:
  use_global_token: false
