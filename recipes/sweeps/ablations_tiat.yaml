# The TIAT claim alone (paper Table 3, top rows: "TIAT suppresses jitter"), 3 seeds: the part of
# ablations.yaml that fits one CPU core in about 40 minutes at demo scale.
#   tho sweep recipes/sweeps/ablations_tiat.yaml --demo --max-parallel 1
name: ablations_tiat
seeds: [1, 2, 3]
untrained: full
untrained_seeds: first   # it depends on no seed (ablations.yaml)
trials:
  - {name: full, recipe: ../full.yaml}
  - {name: wo_tiat, recipe: ../ablations/wo_tiat.yaml}
demo:
  base: ../demo.yaml
table:
  - title: "Table 3 (top): ablation of TIAT"
    rows: [wo_tiat, full]
    columns: [cd_h, cd_o, cd_c, v2v, acc_h, acc_o]
claims:
  - {better: full, worse: wo_tiat, metric: acc_h}
  - {better: full, worse: wo_tiat, metric: acc_o}
  - {better: full, worse: wo_tiat, metric: cd_o}
  - {better: full, worse: wo_tiat, metric: v2v}
