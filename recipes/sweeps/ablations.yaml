# The paper's ablations (Tables 2 and 3) as one sweep:
#   tho sweep recipes/sweeps/ablations.yaml --max-parallel 1            # paper scale (8 GPUs each)
#   tho sweep recipes/sweeps/ablations.yaml --demo --max-parallel 2     # demo scale, synthetic world, CPU
# Every trial runs once per seed (OUT/<trial>/seed=<s>; `--seeds 42`: one pass, the recipes' seed); the
# tables show mean ± std over the seeds and ablation_claims.md checks the paper's claims below.
name: ablations
seeds: [1, 2, 3]
untrained: full          # the `untrained` row: the network `full` starts from, per seed
trials:
  - {name: full, recipe: ../full.yaml}
  - {name: wo_scat, recipe: ../ablations/wo_scat.yaml}
  - name: w_or
    recipe: ../ablations/w_or.yaml
    demo_overrides: [model.spatial.heads=4]
  - {name: wo_tiat, recipe: ../ablations/wo_tiat.yaml}
  - name: wo_rope
    recipe: ../ablations/wo_rope.yaml
    demo_overrides: [model.temporal.layers=2, model.temporal.heads=4, model.temporal.window=16]  # = data.clip_len: no untrained APE position
  - {name: wo_glmd, recipe: ../ablations/wo_glmd.yaml}
  - {name: wo_fg, recipe: ../ablations/wo_fg.yaml}
demo:
  base: ../demo.yaml
table:
  - title: "Table 2: ablation of SCAT"
    rows: [wo_scat, w_or, full]
    columns: [cd_h, cd_o, cd_c, v2v]
  - title: "Table 3: ablation of TIAT and GLMD"
    rows: [wo_tiat, wo_rope, wo_glmd, wo_fg, full]
    columns: [cd_h, cd_o, cd_c, v2v, acc_h, acc_o]
# The paper's claims: `full` lower (better) than the ablation by more than 2 std of the difference
claims:
  - {better: full, worse: wo_tiat, metric: acc_h}
  - {better: full, worse: wo_tiat, metric: acc_o}
  - {better: full, worse: wo_rope, metric: cd_o}
  - {better: full, worse: wo_rope, metric: v2v}
  - {better: full, worse: wo_scat, metric: cd_o}
  - {better: full, worse: w_or, metric: cd_o}
  - {better: full, worse: wo_fg, metric: cd_h}
  - {better: full, worse: wo_fg, metric: cd_o}
  - {better: full, worse: wo_fg, metric: v2v}
  - {better: full, worse: wo_glmd, metric: cd_o}
  - {better: full, worse: wo_glmd, metric: v2v}
