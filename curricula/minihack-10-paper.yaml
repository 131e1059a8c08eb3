# The paper's MiniHack continual-learning experiment (Sec. 4 and 4.4, Appendix D, Tables S1-S3), for GPU hosts:
# the ten navigation tasks in the atomic-to-compositional order, 1e6 steps per task, iterated twice
# (2e7 steps), EWC, all tasks evaluated every 1e5 steps. Results: results.md in the run directory, shaped
# like Table S3 (the paper reports R_final = 0.578 for its method, 0.445 for EWC).
#
# Environment settings are CORA's (the public continual-RL benchmark whose hyper-parameter names Table S1
# uses): reward_win 1, reward_lose 0, penalty_step -0.001, and the 9x9 pixel crop resized to 3x84x84 RGB
# (observation: pixel84). A uniformly random policy scores about +0.87..+0.89 on the Room tasks, +0.19 on
# Corridor-R2, -0.23 on Corridor-R3, -0.04 on CorridorBattle, +0.03 on HideNSeek, 0.00 on HideNSeek-Lava
# (measured here with these settings; docs/FIDELITY.md): report results beside these.
#
# Table S1 -> this file:
#   Num. actors 16                  actors.count (each steps one environment, as CORA's monobeast actors do;
#                                   envs_per_actor only changes throughput and data freshness)
#   Learner threads 2               learner.threads
#   Batch size 25, unroll length 20 learner.batch_size, actors.unroll_length
#   Grad clip 40, reward clip [-1,1] optimizer.grad_clip, learner.reward_clip
#   Entropy cost 0.01, discount 0.99 loss.entropy_cost, loss.discount
#   Learning rate 3e-4              optimizer.lr (RMSProp, IMPALA's optimiser, eps 0.01)
#   EWC lambda 100                  curriculum.regularizer.lambda_ (against losses summed over T and B,
#                                   loss.reduction: sum, as in IMPALA/torchbeast code)
#   EWC, min. task steps 1e6        read as "each task trains 1e6 steps before it is consolidated" (its visit;
#                                   the snapshot at its boundary): min_task_steps 0 (see below)
#   Fisher samples 100              curriculum.regularizer.fisher_samples
#   Normalize Fisher: No            curriculum.regularizer.normalize_fisher: false
#   Replay buffer size 1e6          NOT IMPLEMENTED: dpnet has no replay buffer (the paper does not say what
#                                   its method replays); runs of this file train without replay
#
# EWC minimum task steps: Appendix D says "in each epoch [cycle], EWC was incorporated". Under CORA's rule
# (ewc_per_task_min_frames: the penalty applies only once the task trained now has trained 1e6 steps in the
# run so far; min_task_steps 1_000_000 with scope total here) EWC would be off for the whole first cycle,
# which contradicts that sentence. We ship the reading that agrees with the text: the penalty on from the
# second task of cycle 1 on (min_task_steps 0; every task still trains its 1e6 steps before its snapshot).
# CORA's reading is one line away (min_task_steps: 1_000_000, min_task_steps_scope: total) and is measured
# by benchmarks/compare.py's ewc-cora arm at the quick scale.
name: minihack-10-paper
seed: 1
tasks:  # Appendix D ids 1..10; type and direct reward (Table S2) drive the atomic-to-compositional order
  - {id: MiniHack-Room-Random-5x5-v0, type: room, direct_reward: 0.845}      # 1
  - {id: MiniHack-Corridor-R2-v0, type: corridor, direct_reward: -0.862}     # 2
  - {id: MiniHack-Room-Dark-5x5-v0, type: room, direct_reward: 0.781}        # 3
  - {id: MiniHack-Corridor-R3-v0, type: corridor, direct_reward: -0.748}     # 4
  - {id: MiniHack-Room-Monster-5x5-v0, type: room, direct_reward: 0.677}     # 5
  - {id: MiniHack-CorridorBattle-v0, type: corridor, direct_reward: 0.018}   # 6
  - {id: MiniHack-Room-Trap-5x5-v0, type: room, direct_reward: 0.816}        # 7
  - {id: MiniHack-HideNSeek-v0, type: hide-and-seek, direct_reward: 0.019}   # 8
  - {id: MiniHack-Room-Ultimate-5x5-v0, type: room, direct_reward: 0.565}    # 9
  - {id: MiniHack-HideNSeek-Lava-v0, type: hide-and-seek, direct_reward: 0.026}  # 10
env:
  observation: pixel84
  env_kwargs: {reward_win: 1, reward_lose: 0, penalty_step: -0.001}
actors:
  count: 16
  envs_per_actor: 1
  unroll_length: 20
learner:
  batch_size: 25
  threads: 2
  reward_clip: 1.0
loss:
  discount: 0.99
  entropy_cost: 0.01
  baseline_cost: 0.5
  reduction: sum
optimizer:
  name: rmsprop
  lr: 3.0e-4
  eps: 0.01
  alpha: 0.99
  grad_clip: 40
# The paper's DPNet-CNN (Appendix D, Fig. S5), copied from curricula/models/minihack-paper-cnn.yaml (YAML
# has no include; keep the two in step). 3x84x84 -> three CNN blocks of 32 channels at 42x42 with span-2
# auxiliary branches and full gating -> MLP 512 -> heads; about 29M parameters per network.
model:
  arch: dpnet-cnn
  channels: [32, 32, 32]
  block_convs: 2
  kernel: 3
  pool: [3, 2]
  hidden: [512]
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
curriculum:
  # Our reconstruction of Sec. 4.4's rule gives ids 1, 6, 7, 4, 3, 2, 5, 10, 9, 8: the paper's type pattern
  # (its order is 1, 6, 7, 4, 3, 2, 5, 8, 9, 10; it puts 8 before 10 against its own ranking rule).
  order: atomic-to-compositional
  steps_per_task: 1_000_000
  cycles: 2
  regularizer:
    kind: ewc
    lambda_: 100
    fisher_samples: 100
    normalize_fisher: false
    online: false
    min_task_steps: 0  # the penalty from the second task on, in both cycles (see the header)
    min_task_steps_scope: total
  smoothness: {weight: 0.0}  # Sec. 4: alpha = 0 on MiniHack (low-frequency actions arise without it)
  evaluation:
    every_steps: 100_000   # Appendix D: all tasks every 1e5 steps
    episodes: 10           # M: not stated in the paper
    actors: 2              # of the 16; the other 14 keep training during an evaluation
    greedy: false
