# The peers' 213k glyph-crop CNN (Embedding(5977,16) -> two 3x3 convs of 32 -> FC 128) with an LSTM(128)
# core: dpnet's twin of Sample Factory's `--use_rnn=True --rnn_size=128` run on Corridor-R2
# (benchmarks/learn.py --tasks corridor; BENCHMARKS.md, "Corridor-R2 to 0.9").
model:
  arch: cnn
  core: {kind: lstm, hidden: 128}
example_spaces:
  observation: {shape: [9, 9], dtype: int16}
  action: {discrete: 11}
