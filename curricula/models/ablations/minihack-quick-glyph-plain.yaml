# The plain backbone of ../minihack-quick-glyph.yaml (span 0, no gates): the same CNN blocks without
# DPNet's branches, for the issue-3 comparison 'DPNet learns at least as fast as its plain backbone'.
model:
  arch: dpnet-cnn
  embedding_dim: 16
  channels: [32, 32]
  block_convs: 1
  kernel: 3
  pool: [3, 2]
  hidden: [128]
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
  action: {discrete: 8}
