# The SCAT claims alone (paper Table 2: w/o SCAT -> w/ OR -> w/ OR & HI), at demo scale; meant for
# worlds where the object is hidden behind the person, which is where the human's injection into
# the object tokens (HI) should help:
#   tho sweep recipes/sweeps/ablations_scat.yaml --demo --max-parallel 2 data.world.occlusion=0.4
# (give such a world its own data folder: THO_DATA=... ; docs/results/ablations.md)
name: ablations_scat
seeds: [1, 2, 3]
untrained: full
untrained_seeds: first   # it depends on no seed (ablations.yaml)
trials:
  - {name: full, recipe: ../full.yaml}
  - name: w_or
    recipe: ../ablations/w_or.yaml
    demo_overrides: [model.spatial.heads=4]
  - {name: wo_scat, recipe: ../ablations/wo_scat.yaml}
demo:
  base: ../demo.yaml
table:
  - title: "Table 2: ablation of SCAT"
    rows: [wo_scat, w_or, full]
    columns: [cd_h, cd_o, cd_c, v2v, acc_h, acc_o]
claims:                  # as in ablations.yaml
  - {better: w_or, worse: wo_scat, metric: cd_o}
  - {better: w_or, worse: wo_scat, metric: v2v}
  - {better: full, worse: w_or, metric: cd_o}
  - {better: full, worse: w_or, metric: v2v}
  - {better: full, worse: wo_scat, metric: cd_o}
  - {better: full, worse: wo_scat, metric: v2v}
  - {better: full, worse: w_or, metric: cd_c}
