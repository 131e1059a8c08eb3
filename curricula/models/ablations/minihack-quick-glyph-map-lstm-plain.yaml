# The plain twin of minihack-quick-glyph-map-lstm.yaml (no branches, no gates) for the ten-task comparison:
# the same glyph-map input, 3/3 pre-pool, two 16-channel convolutions, 2/2 pool, crop and blstats encoders
# and LSTM(128) core, with a wider merged MLP (144) so the parameter counts match: 411,412 vs 405,396 with
# the 11-action union (+1.5%).
model:
  arch: cnn
  embedding_dim: 16
  channels: [16, 16]
  kernel: 3
  padding: 1
  hidden: [144]
  activation: elu
  shared_trunk: true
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
