# The paper's quadruped progressive training (Sec. 3.3 and 4, Appendix B), for big hosts: two stages of two
# sub-stages each, walking (atomic) first with the smoothness reward, then walking and parkour
# (compositional) in parallel with EWC, weight decay and the network grown into a DPNet.
#
#   stage 1a  walk          Flat, Slope, Stairs in parallel (equal shares), smoothness reward on
#   stage 1b  walk-gaps     the same walking terrains with gaps added (Fig. S1j), to pre-train the gaze
#   stage 2a  parkour-a     walking 40% + parkour 60% of the actors (the 4:6 ratio of Sec. 4), the parkour
#                           share 50% Gap / 50% Climb; grow: dpnet adds the auxiliary branches at its start;
#                           EWC on, smoothness off, weight decay on (Appendix B, Dohare et al. 2024)
#   stage 2b  parkour-b     walking 40% + parkour 60%, the parkour share 25% each Gap/Climb/Hurdle/TiltedRamp
#
# Shares are relative weights, normalised per stage: 2a: 3 walking x 4 = 12 of 30 (40%), 2 parkour x 9 = 18
# of 30 (60%, 50/50); 2b: 12 of 30 walking, 4 parkour x 4.5 = 18 of 30 (60%, 25% each). With 30 actors
# largest-remainder rounding gives exactly 4+4+4 walking and 9+9 (2a) or 5+5+4+4 (2b) parkour actors.
# 30 actors x 150 envs = 4500 robots, the paper's count.
#
# Not in the paper, chosen here (marked PLACEHOLDER): the step budgets, the smoothness weight, the EWC
# lambda and the weight decay; the optimiser settings follow legged_gym's PPO (Adam, grad-norm clip 1).
# The paper trains with PPO; dpnet is IMPALA-style and runs PPO as its clipped surrogate on V-trace targets
# computed once per batch (loss.policy_loss: ppo-clip), 5 epochs x 4 minibatches, actors that wait for new
# parameters between unrolls. The critic reads the policy's observation; the quick arms
# (locomotion-*-quick.yaml) give it the 15 privileged values as well (privileged_obs with model.actor_obs /
# critic_obs).
name: locomotion-paper
seed: 1
tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Slope-v0, name: Slope, type: walking}
  - {id: dpnet/Go1-Stairs-v0, name: Stairs, type: walking}
  - {id: dpnet/Go1-Flat-v0, name: Flat-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Slope-v0, name: Slope-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Stairs-v0, name: Stairs-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour}
  - {id: dpnet/Go1-Climb-v0, name: Climb, type: parkour}
  - {id: dpnet/Go1-Hurdle-v0, name: Hurdle, type: parkour}
  - {id: dpnet/Go1-TiltedRamp-v0, name: TiltedRamp, type: parkour}
env:
  observation: proprio-scandots
  # 2 x 10 tiles per actor, difficulty levels 1..10 along the columns (the TLR grid's levels; no
  # adaptive terrain curriculum)
  # near-rigid foot contacts, as the paper's PhysX ground (the Menagerie foot's soft pad sinks ~20 mm; see
  # curricula/locomotion-progressive-quick.yaml)
  env_kwargs: {difficulty: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10], tiles: [2, 10], robot: {foot_solimp: [0.9, 0.95, 0.001]}}
actors:
  count: 30
  envs_per_actor: 150
  unroll_length: 24          # legged_gym's steps per env per iteration
  wait_for_new_params: true  # near on-policy batches for PPO's epochs (see locomotion-quick.yaml)
learner:
  batch_size: 1024
  epochs: 5                  # rsl_rl's PPO: 5 passes x 4 minibatches of random steps per batch
  minibatches: 4
  reward_clip: null
  max_policy_lag: 5
loss:
  discount: 0.99
  lambda_: 0.95
  entropy_cost: 0.01
  baseline_cost: 1.0
  reduction: mean
  policy_loss: ppo-clip
  ppo_clip: 0.2
  normalize_advantages: true
optimizer:
  name: adam
  lr: 1.0e-3
  eps: 1.0e-8
  grad_clip: 1.0
  lr_schedule: adaptive-kl   # rsl_rl's schedule, desired KL 0.01
  desired_kl: 0.01
# The plain MLP of stage 1 (Appendix B, Fig. S2): the paper's actor network without branches and gates,
# copied from curricula/models/ablations/locomotion-paper-table2-mlp.yaml (YAML has no include; keep them in
# step; its observation slices follow actors/envs/quadruped/observations.py). grow: dpnet in stage 2a turns
# it into the network of curricula/models/locomotion-paper-mlp.yaml (span 3, backbone gating on).
model:
  arch: dpnet-mlp
  encoders:
    - {name: scandots, start: 0, size: 792, hidden: [64, 20]}
    - {name: past_joints, start: 801, size: 96, hidden: [64], out: 32}
  hidden: [402, 280, 295, 136, 94]
  activation: elu
  gating: light
  span: 0
  shortcuts: true
  self_dilation: true
  backbone_gating: false
  branch_gating: true
  proc_layers: 3
  gate_layers: 2
  gate_hidden: [80, 80, 80, 40, 40]
  init: {proc_scale: 0.01, gate_scale: 0.01, backbone_gate: 0.99, branch_gate: 0.01}
  shared_trunk: false
  init_log_std: 0.0
curriculum:
  smoothness:
    weight: 1.0e-4   # PLACEHOLDER alpha_smooth (per step, not scaled by dt; see locomotion-quick.yaml for the scale)
    epsilon: 0.0     # Sec. 4: "in the second stage, we removed the smoothness reward" (eq. 6 allows 0 < eps < 1)
  regularizer:       # the settings of the stages with regularize: true
    kind: ewc
    lambda_: 1.0     # PLACEHOLDER, against mean-reduced losses
    fisher_samples: 100
    normalize_fisher: false
    min_task_steps: 0   # the penalty applies from the first step of stage 2 (snapshots taken at stage ends)
    online: true        # one anchor, the newest (walk and walk-gaps both end in a snapshot; see the quick arm)
  evaluation: {every_steps: 50_000_000, episodes: 20, actors: 2, greedy: true}
  stages:
    - name: walk
      steps: 200_000_000          # PLACEHOLDER
      role: atomic
      tasks: [{task: Flat}, {task: Slope}, {task: Stairs}]
    - name: walk-gaps
      steps: 100_000_000          # PLACEHOLDER
      role: atomic
      tasks: [{task: Flat-Gaps}, {task: Slope-Gaps}, {task: Stairs-Gaps}]
    - name: parkour-a
      steps: 300_000_000          # PLACEHOLDER
      role: compositional
      regularize: true
      weight_decay: 1.0e-4        # PLACEHOLDER
      grow: dpnet
      grow_model: {span: 3, backbone_gating: true}
      tasks:
        - {task: Flat, share: 4}
        - {task: Slope, share: 4}
        - {task: Stairs, share: 4}
        - {task: Gap, share: 9}
        - {task: Climb, share: 9}
    - name: parkour-b
      steps: 300_000_000          # PLACEHOLDER
      role: compositional
      regularize: true
      weight_decay: 1.0e-4        # PLACEHOLDER
      tasks:
        - {task: Flat, share: 4}
        - {task: Slope, share: 4}
        - {task: Stairs, share: 4}
        - {task: Gap, share: 4.5}
        - {task: Climb, share: 4.5}
        - {task: Hurdle, share: 4.5}
        - {task: TiltedRamp, share: 4.5}
