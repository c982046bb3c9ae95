# The paper's ablations (Tables 2 and 3) as one sweep:
#   tho sweep recipes/sweeps/ablations.yaml --max-parallel 1            # paper scale (8 GPUs each)
#   tho sweep recipes/sweeps/ablations.yaml --demo --max-parallel 2     # demo scale, synthetic world, CPU
# Every trial runs once per seed (OUT/<trial>/seed=<s>; `--seeds 42`: one pass, the recipes' seed); the
# tables show mean ± std over the seeds and ablation_claims.md checks the paper's claims below.
name: ablations
seeds: [1, 2, 3]
untrained: full          # the `untrained` row: the network `full` starts from,
untrained_seeds: first   # at the first seed only: it depends on no seed (zero-initialised output layers;
                         # tests/test_fit_e2e.py; ablations-v3 measured the same figures at all three)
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
# The paper's claims, each one its text makes (Sec. 4.3), with the metrics it names or, where it
# names none, those its table shows moving: `better` lower than `worse` by more than 2 std of the
# difference (ablation_claims.md)
claims:
  # SCAT: "improvements in object-related metrics (CD_o and V2V) demonstrate that both modules
  # effectively enhance object motion reconstruction" (Table 2: w/o SCAT -> w/ OR -> w/ OR&HI)
  - {better: w_or, worse: wo_scat, metric: cd_o}
  - {better: w_or, worse: wo_scat, metric: v2v}
  - {better: full, worse: w_or, metric: cd_o}
  - {better: full, worse: w_or, metric: v2v}
  - {better: full, worse: wo_scat, metric: cd_o}
  - {better: full, worse: wo_scat, metric: v2v}
  # HI: "more plausible contact at interaction"
  - {better: full, worse: w_or, metric: cd_c}
  # TIAT: without it "the reconstruction quality notably declines" and "a marked increase in
  # acceleration error" (Table 3: CD_o 16.45 vs 13.36, V2V 27.31 vs 21.68, Acc 1.12 / 1.97 vs 0.79 / 1.02)
  - {better: full, worse: wo_tiat, metric: cd_o}
  - {better: full, worse: wo_tiat, metric: v2v}
  - {better: full, worse: wo_tiat, metric: acc_h}
  - {better: full, worse: wo_tiat, metric: acc_o}
  # RoPE "better captures intrinsic relative motion dynamics" than APE + sliding windows (Table 3:
  # CD_o 13.60, V2V 22.74; Acc 0.84 / 1.20, its largest gaps)
  - {better: full, worse: wo_rope, metric: cd_o}
  - {better: full, worse: wo_rope, metric: v2v}
  - {better: full, worse: wo_rope, metric: acc_h}
  - {better: full, worse: wo_rope, metric: acc_o}
  # GLMD's crop: "the degradation in geometric metrics (CD_o and V2V)" without it
  - {better: full, worse: wo_glmd, metric: cd_o}
  - {better: full, worse: wo_glmd, metric: v2v}
  # f^g: "a significant increase in reconstruction errors across all spatially aligned metrics"
  - {better: full, worse: wo_fg, metric: cd_h}
  - {better: full, worse: wo_fg, metric: cd_o}
  - {better: full, worse: wo_fg, metric: cd_c}
  - {better: full, worse: wo_fg, metric: v2v}
