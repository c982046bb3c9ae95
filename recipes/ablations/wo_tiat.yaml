# Ablation w/o TIAT (Table 3, row 1): no temporal transformer, single-frame prediction.
base: ../full.yaml

run:
  name: wo_tiat

model:
  temporal:
    name: none
  frame_token_mask: 0   # no temporal block to recover a masked frame (the demo masks a quarter)
