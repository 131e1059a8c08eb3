# Fig. 6 order study (c: compositional to atomic), quick budget for a 2-core CPU: each task trained once (as in Fig. 6),
# 1e5 steps per task = 1e6 steps, 8-11 minutes at ~1500-2000 env steps/s plus a few minutes of evaluation
# (every 5e4 steps, 5 episodes per task). The three files minihack-10-order-{by-type,a2c,c2a}.yaml differ
# only in the task order (and by-type in the task types), so their R_final compare orders (the paper:
# about 0.40 by type, 0.46 atomic-to-compositional, 0.36 compositional-to-atomic).
#
# EWC with min_task_steps 0: under Table S1's 1e6 minimum counted over the whole run (scope total) a task
# trained once never reaches the minimum before its visit ends, so EWC would never apply; here it applies
# from the first step of every task after the first.
name: minihack-10-order-c2a
seed: 1
tasks:  # Appendix D ids; direct reward of Table S2
  - {id: MiniHack-Room-Random-5x5-v0, type: room, direct_reward: 0.845}  # 1
  - {id: MiniHack-Corridor-R2-v0, type: corridor, direct_reward: -0.862}  # 2
  - {id: MiniHack-Room-Dark-5x5-v0, type: room, direct_reward: 0.781}  # 3
  - {id: MiniHack-Corridor-R3-v0, type: corridor, direct_reward: -0.748}  # 4
  - {id: MiniHack-Room-Monster-5x5-v0, type: room, direct_reward: 0.677}  # 5
  - {id: MiniHack-CorridorBattle-v0, type: corridor, direct_reward: 0.018}  # 6
  - {id: MiniHack-Room-Trap-5x5-v0, type: room, direct_reward: 0.816}  # 7
  - {id: MiniHack-HideNSeek-v0, type: hide-and-seek, direct_reward: 0.019}  # 8
  - {id: MiniHack-Room-Ultimate-5x5-v0, type: room, direct_reward: 0.565}  # 9
  - {id: MiniHack-HideNSeek-Lava-v0, type: hide-and-seek, direct_reward: 0.026}  # 10
env:
  observation: glyph-crop
  env_kwargs: {reward_win: 1, reward_lose: 0, penalty_step: -0.001}  # CORA's rewards, as the paper file
actors:
  count: 2
  envs_per_actor: 16
  unroll_length: 20
learner:
  batch_size: 32
  max_policy_lag: 20
  reward_clip: 1.0
  log_every_s: 10
loss:
  discount: 0.99
  entropy_cost: 0.01
  baseline_cost: 0.5
  reduction: sum
optimizer:
  name: rmsprop
  lr: 3.0e-4
  eps: 0.01
  grad_clip: 40
# Compact DPNet-CNN, copied from curricula/models/minihack-quick-glyph.yaml (YAML has no include; keep
# the two in step): 9x9 glyph ids embedded to 16 channels, two 32-channel CNN blocks (3/2 max-pool in
# the first) with span-1 branches and full gating, MLP 128, ELU, shared trunk, PyTorch-default backbone init.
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
curriculum:
  # Fig. 6c: the exact reverse of the atomic-to-compositional order: ids 8, 9, 10, 5, 2, 3, 4, 7, 6, 1
  order: compositional-to-atomic
  steps_per_task: 100_000
  cycles: 1
  regularizer:
    kind: ewc
    lambda_: 100
    fisher_samples: 100
    normalize_fisher: false
    min_task_steps: 0
  smoothness: {weight: 0.0}
  evaluation: {every_steps: 50_000, episodes: 5, actors: 1, greedy: false}
