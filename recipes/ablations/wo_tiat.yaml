# Ablation w/o TIAT (Table 3, row 1): no temporal transformer, single-frame prediction.
base: ../full.yaml

run:
  name: wo_tiat

model:
  temporal:
    name: none
