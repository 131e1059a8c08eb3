# Compact DPNet-CNN for `env.observation: glyph-map` (the MiniHack/NLE baseline model's input: the full
# 21x79 glyph map, the 9x9 crop and the 27 blstats, packed in one int16 vector; actors/envs/observations.py).
# Layout as in NLE's NetHackNet, scaled down to the quick configs' budget (270,785 parameters with 8
# actions; minihack-quick-glyph.yaml has 274,121): one 16-d glyph embedding for map and crop; the map
# through three branched CNN blocks of one 32-channel 3x3 convolution each (a 3/3 max-pool in block 1:
# 21x79 -> 7x27), max-pooled 5/4 to 32x2x7 and flattened; the crop through two valid 3x3 convolutions of
# 16 channels and a 1x1 to 8 (8x5x5); the blstats (/8192, in [0, 1]) through an MLP 32, 32; the three
# codes concatenated (680) -> MLP 64 -> policy and value heads; ELU, one shared trunk.
# DPNet's branches (span 1, full gating: a gated shortcut and a gated self-dilation per block) are in the
# full-map conv trunk, the largest part after the embedding (124,256 of the trunk's 270,200: embedding
# 95,632, merged MLP 43,584, crop 4,776, blstats 1,952) and nearly all of the compute (`dpnet model-info`).
# Parameter-matched plain twin: ablations/minihack-quick-glyph-map-plain.yaml (258,337).
model:
  arch: dpnet-cnn
  embedding_dim: 16
  channels: [32, 32, 32]
  block_convs: 1
  kernel: 3
  pool: [3, 3]
  hidden: [64]
  activation: elu
  gating: full
  span: 1
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 16
  shared_trunk: true
  init: {backbone: default}
  glyph_map:
    crop_channels: [16, 16]
    crop_out: 8
    blstats_hidden: [32, 32]
    map_pool: [5, 4]
example_spaces:
  observation: {shape: [1767], dtype: int16}
  action: {discrete: 8}
