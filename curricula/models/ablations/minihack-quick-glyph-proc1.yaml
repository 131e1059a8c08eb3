# A cheaper variant of ../minihack-quick-glyph.yaml (the shipped quick DPNet-CNN) for a speed screen: every
# processing module is one 3x3 convolution instead of two (proc_layers 1; Appendix D has two), and the MLP is
# 165 wide instead of 128 so the parameter count stays matched (274,525 against 274,508 with the ten tasks'
# 11 actions). FLOPs per sample 3.01M against 4.71M (the plain twin: 1.53M). BENCHMARKS.md section 4,
# "The shipped quick config at its own budget", has its screen.
model:
  arch: dpnet-cnn
  embedding_dim: 16
  channels: [32, 32]
  block_convs: 1
  kernel: 3
  pool: [3, 2]
  hidden: [165]
  activation: elu
  gating: full
  span: 1
  proc_layers: 1
  gate_layers: 2
  gate_hidden: 16
  shared_trunk: true
  init: {backbone: default}
example_spaces:
  observation: {shape: [9, 9], dtype: int16}
  action: {discrete: 11}
