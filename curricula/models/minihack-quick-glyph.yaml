# Compact DPNet-CNN for the quick MiniHack curricula on a 2-core CPU, built on the plain baseline's
# backbone (learner/models/plain.py, the peers' 213k glyph CNN): the 9x9 glyph crop embedded to 16 channels, two CNN blocks of one 32-channel 3x3 convolution each (a 3/2 max-pool in
# block 1 turns 9x9 into 4x4), MLP 128, ELU, one shared trunk for policy and value; span 1 with full
# gating (every block gets a gated shortcut from its predecessor's input and a gated self-dilation
# branch). The backbone keeps PyTorch's default initialisation like the plain network (init.backbone:
# default): with Kaiming init its initial logits spread by ~1 (policy entropy 1.80 of 2.08) and it
# needed 2-3x the plain network's steps on Room-Random-5x5; see BENCHMARKS.md (issue 3).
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
  span: 1
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 16
  shared_trunk: true
  init: {backbone: default}
example_spaces:
  observation: {shape: [9, 9], dtype: int16}
  action: {discrete: 8}
