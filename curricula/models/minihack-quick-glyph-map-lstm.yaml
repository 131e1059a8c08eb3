# The quick DPNet-CNN for the ten-task comparison on a 2-core CPU: the glyph-map observation (the full 21x79
# map, the 9x9 crop and the blstats; actors/envs/observations.py) and an LSTM(128) core, as the MiniHack/NLE
# baseline agents have, at a cost the CPU can pay. The embedded map (16-d) is max-pooled 3/3 before the
# trunk (21x79 -> 7x26: nine times fewer positions than the full-resolution trunk of
# minihack-quick-glyph-map.yaml, whose learner ran 4-8x slower), then two branched 16-channel CNN blocks
# (span 1, full gating: gated shortcut and self-dilation per block), max-pooled 2/2 and flattened; crop
# convs 16, 16 -> 1x1 to 8; blstats MLP 32, 32; concatenated -> MLP 128 -> LSTM 128 -> heads.
# 405,396 parameters with the 11-action union of the ten tasks; parameter-matched plain twin:
# ablations/minihack-quick-glyph-map-lstm-plain.yaml (411,412, +1.5%).
model:
  arch: dpnet-cnn
  embedding_dim: 16
  channels: [16, 16]
  block_convs: 1
  kernel: 3
  hidden: [128]
  activation: elu
  gating: full
  span: 1
  proc_layers: 2
  gate_layers: 2
  gate_hidden: 8
  shared_trunk: true
  init: {backbone: default}
  core: {kind: lstm, hidden: 128}
  glyph_map:
    crop_channels: [16, 16]
    crop_out: 8
    blstats_hidden: [32, 32]
    map_input_pool: [3, 3]
    map_pool: [2, 2]
example_spaces:
  observation: {shape: [1767], dtype: int16}
  action: {discrete: 11}
