# The paper's ablations (Tables 2 and 3) as one sweep:
#   tho sweep recipes/sweeps/ablations.yaml --max-parallel 1            # paper scale (8 GPUs each)
#   tho sweep recipes/sweeps/ablations.yaml --demo --max-parallel 2     # demo scale, synthetic world, CPU
name: ablations
trials:
  - {name: full, recipe: ../full.yaml}
  - {name: wo_scat, recipe: ../ablations/wo_scat.yaml}
  - name: w_or
    recipe: ../ablations/w_or.yaml
    demo_overrides: [model.spatial.heads=4]
  - {name: wo_tiat, recipe: ../ablations/wo_tiat.yaml}
  - name: wo_rope
    recipe: ../ablations/wo_rope.yaml
    demo_overrides: [model.temporal.layers=2, model.temporal.heads=4, model.temporal.window=32]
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
