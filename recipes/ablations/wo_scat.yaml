# Ablation w/o SCAT (Table 2, row 1): SCAT removed, f^O = F^O.
base: ../full.yaml

run:
  name: wo_scat

model:
  spatial:
    name: none
