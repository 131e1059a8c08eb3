# The parameter-matched plain twin of ../minihack-quick-glyph.yaml for the memoryless ten-task comparison
# (benchmarks/compare.py --observation glyph-crop): its span-0 backbone (the same embedding and CNN blocks,
# no branches, no gates) with a wider MLP (200 instead of 128), so the counts match within 1%: 272,132 vs
# 274,508 with the 11-action union of the ten tasks.
model:
  arch: dpnet-cnn
  embedding_dim: 16
  channels: [32, 32]
  block_convs: 1
  kernel: 3
  pool: [3, 2]
  hidden: [200]
  activation: elu
  gating: full
  span: 0
  backbone_gating: false
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 16
  shared_trunk: true
  init: {backbone: default}
example_spaces:
  observation: {shape: [9, 9], dtype: int16}
  action: {discrete: 11}
