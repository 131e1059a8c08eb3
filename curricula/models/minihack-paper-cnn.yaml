# DPNet-CNN of the paper's MiniHack experiments (Appendix D, Fig. S5), for GPU hosts.
# 3x84x84 RGB (CORA's 9x9 pixel crop resized to 84x84, uint8) -> CNNBlock_1 (conv, 3/2 max-pool, conv)
# -> F_1 32x42x42 -> CNNBlock_2 -> F_2 -> CNNBlock_3 -> F_3 (all 32x42x42) -> MLP 512 (F_4) -> heads.
# Auxiliary branches (full gating, span 2) on the CNN blocks only; processing modules are two 3x3 convs
# (the one from the 84x84 input is strided), gates two MLP layers + sigmoid on the spatially pooled
# feature, one gate per channel. The critic is a second network of the same architecture.
# `dpnet model-info curricula/models/minihack-paper-cnn.yaml` prints ~58M parameters (29M per network,
# almost all in the 32*42*42 -> 512 layer).
model:
  arch: dpnet-cnn
  channels: [32, 32, 32]     # one entry per CNN block (F_1..F_3)
  block_convs: 2             # convolutions per block
  kernel: 3
  pool: [3, 2]               # max-pool kernel 3, stride 2 (padding 1) after the first conv of block 1
  hidden: [512]              # unbranched MLP after the blocks (F_4)
  activation: relu
  gating: full
  span: 2
  shortcuts: true
  self_dilation: true
  backbone_gating: true
  branch_gating: true
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 32
  init: {proc_scale: 0.01, gate_scale: 0.01, backbone_gate: 0.99, branch_gate: 0.01}
  shared_trunk: false
# Not part of the model: the spaces `dpnet model-info` builds it for. The task set defines the union
# action space (8 compass moves for the navigation tasks here).
example_spaces:
  observation: {shape: [3, 84, 84], dtype: uint8}
  action: {discrete: 8}
