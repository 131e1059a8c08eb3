# The embedded default of `dpnet run`: one MiniHack task, the peers' compact glyph model, a budget that
# finishes on 2 CPU cores in about ten minutes. MiniHack's default rewards (reward_win 1, penalty_step -0.01),
# as in the peer benchmarks: a random policy scores about 0.72 here, a solved policy about 0.97.
name: minihack-room-quick
seed: 1
tasks:
  - id: MiniHack-Room-Random-5x5-v0
    type: room
env:
  observation: glyph-crop
actors:
  count: 2
  envs_per_actor: 16
  unroll_length: 20
learner:
  batch_size: 32
  max_policy_lag: 20
  log_every_s: 10
loss:
  discount: 0.99
  entropy_cost: 0.01
  baseline_cost: 0.5
optimizer:
  name: rmsprop
  lr: 6.0e-4
  eps: 0.01
  grad_clip: 40
model:
  arch: cnn            # Embedding(5977,16) -> 2 x conv3x3(32) -> FC 128 -> heads (213k parameters)
curriculum:
  order: explicit
  steps_per_task: 1_000_000
  cycles: 1
