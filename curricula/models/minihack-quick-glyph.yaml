# Compact DPNet-CNN for the quick MiniHack curricula on a 2-core CPU: the 9x9 glyph crop (integer
# glyph ids) embedded to 8 channels, three CNN blocks of 16 channels (a 3/2 max-pool in block 1 turns
# 9x9 into 5x5), MLP 128, span 2 with full gating as in the paper's network.
model:
  arch: dpnet-cnn
  embedding_dim: 8
  channels: [16, 16, 16]
  block_convs: 2
  kernel: 3
  pool: [3, 2]
  hidden: [128]
  activation: relu
  gating: full
  span: 2
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 16
  shared_trunk: false
example_spaces:
  observation: {shape: [9, 9], dtype: int16}
  action: {discrete: 8}
