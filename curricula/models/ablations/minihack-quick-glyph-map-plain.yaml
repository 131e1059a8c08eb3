# Parameter-matched plain twin of ../minihack-quick-glyph-map.yaml (258,337 parameters with 8 actions vs
# the DPNet's 270,785: -4.6%): the same glyph-map layout (16-d embedding for map and crop; crop 16, 16 ->
# 1x1 8; blstats MLP 32, 32; map max-pooled 5/4 after the convs; merged MLP 64; ELU; shared trunk) with
# plain 'same' 3x3 convolutions over the full map, widened from 32 to 64 channels so the budget the DPNet
# spends on branches and gates goes to the backbone. (The DPNet's own plain backbone, span 0, has
# 169,665; `dpnet model-info ../minihack-quick-glyph-map.yaml` prints it.)
model:
  arch: cnn
  embedding_dim: 16
  channels: [64, 64, 64]
  kernel: 3
  padding: 1
  pool: [3, 3]
  hidden: [64]
  activation: elu
  shared_trunk: true
  glyph_map:
    crop_channels: [16, 16]
    crop_out: 8
    blstats_hidden: [32, 32]
    map_pool: [5, 4]
example_spaces:
  observation: {shape: [1767], dtype: int16}
  action: {discrete: 8}
