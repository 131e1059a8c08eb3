# The quick form of minihack-10-paper.yaml for a 2-core CPU: the same ten tasks, types, direct rewards and
# atomic-to-compositional order, CORA's rewards and the same two cycles, but the 9x9 glyph crop, a compact
# DPNet-CNN, 1/20 of the budget (5e4 steps per task) and no EWC: the quick comparison's best continual
# setting (below).
#
# Budget arithmetic: 10 tasks x 2 cycles x 5e4 steps = 1e6 training steps; at the ~1500-2000 env steps/s the
# peers' glyph CNN reaches on 2 cores (2 actors x 16 envs) that is 8-11 minutes; measured with this file's
# DPNet-CNN, evaluation included, 640-670 s (the plain twin network: 320-330 s) before evaluation rounds ran
# as one job; 661-697 s after against 705-777 s before on one day of a drifting host (BENCHMARKS.md section
# 1, "Evaluation rounds in one job per evaluator"). Evaluation: every 5e4 steps (each task boundary) plus
# step 0 = 21 rounds x 10 tasks x 5 episodes per mode on one actor while the other trains, all ten tasks
# stepped together (8-10 s a round for this DPNet with fresh weights). Well under an hour in total.
#
# Measured (BENCHMARKS.md section 4, "The shipped quick config at its own budget", 5 seeds): R_final 0.562 +- 0.019
# against naive fine-tuning's 0.562 +- 0.015 on the same budget (paired -0.000 +- 0.013: a tie); random 0.403.
#
# Why no EWC (BENCHMARKS.md section 4, "What EWC costs", three seeds at 80,000 steps per visit, paired by
# seed): the same DPNet and order with Table S1's EWC (lambda 100, the penalty from the second task on) ended
# at R_final 0.556, without it at 0.586, higher on every seed (+0.027 to +0.032); the plain network loses the
# same to EWC (naive 0.596, EWC 0.550). At this budget the sequence is limited by how well the hard tasks are
# learnt, not by forgetting, so the penalty costs plasticity and buys nothing. No continual arm is above
# naive fine-tuning by more than the seed spread (five seeds with the stopped exploration bonus: DPNet
# without EWC 0.616, naive 0.608, paired +0.007 +- 0.019). For the paper's full progressive training put back its
# regulariser, as minihack-10-paper.yaml has it:
#   regularizer: {kind: ewc, lambda_: 100, fisher_samples: 100, normalize_fisher: false, min_task_steps: 0}
# (benchmarks/compare.py's dpnet arm; min_task_steps: 50_000 with scope total is CORA's rule, its ewc-cora arm).
name: minihack-10-quick
seed: 1
tasks:  # Appendix D ids; type and direct reward of Table S2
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
  # DPNet's gate networks in optimiser groups of their own (lr x 10, eps 1e-8): with RMSProp's eps 0.01 a
  # gate, whose gradient is scaled by p(1 - p) ~ 0.01 at its closed start, moves ~3e-6 per update and
  # never opens (BENCHMARKS.md, "Continual sequence": R_final 0.345 frozen, 0.423 trainable)
  gate_lr_scale: 10
  gate_eps: 1.0e-8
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
  order: atomic-to-compositional   # ids 1, 6, 7, 4, 3, 2, 5, 10, 9, 8
  steps_per_task: 50_000
  cycles: 2
  regularizer: {kind: none}  # see the header: EWC costs R_final at this budget
  smoothness: {weight: 0.0}
  evaluation: {every_steps: 50_000, episodes: 5, actors: 1, greedy: false}
