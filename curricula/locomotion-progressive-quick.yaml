# Progressive training (the paper's Sec. 3.3 / Appendix B schedule, curricula/locomotion-paper.yaml) at a quick
# budget for a 2-core CPU: 6M steps, about 30-40 minutes (2 actors x 128 robots, ~3,000 env steps/s on the
# terrain-curriculum worlds). One of the four arms of benchmarks/locomotion_compare.py (same total steps):
#
#   stage 1a  walk       Flat, Slope, Stairs; smoothness on; scandots through the DPNet-MLP's scandot encoder
#   stage 1b  walk-gaps  the walking terrains with gaps (Fig. S1j)
#   stage 2a  parkour-a  grow: dpnet (span 3 branches), EWC snapshot of stage 1, smoothness off (epsilon 0),
#                        weight decay; walking + Gap, Climb
#   stage 2b  parkour-b  walking + Gap, Climb, Hurdle, TiltedRamp
#
# Actors: with 2 actors and 3-7 tasks per stage, the actors rotate over the stage's tasks every 98,304 steps
# (rotate_every_steps; 16 batches of 2 x 128 x 24), each task's turns by its share, so the time split is
# the shares below (Appendix B's 4:6 walking:parkour, 50/50 then 25% each within parkour): in 2a the 30
# actor-turns go 4, 4, 4, 9, 9. (Before 2026-12-23 a rotation gave every task the same time, 3:2 in 2a and
# 3:4 in 2b; the records of that date and earlier ran so.) Two actors of 128 robots rather than more
# actors of fewer robots: each actor process pays its policy call and per-step numpy once per step whatever
# its robot count (about 5 ms at 25 robots against 0.1-0.4 ms of physics per robot), so on 2 cores 2 x 128
# gives the most env steps per second (BENCHMARKS.md, issue 14).
# Terrain curriculum (legged_gym): each robot's level moves up when it crossed its tile and down when it
# walked too little; 1 row x 10 levels per world, robots start at levels 1-3; logged as
# curriculum/terrain_level/<task>. Command curriculum on the walking terrains: vx in [0, 1] at first, x/y
# and yaw ranges widening by 0.1 (to [-1, 1]) whenever tracking exceeds 80% of its maximum.
# Critic: the DPNet-MLP's critic is a second network of the same shape (shared_trunk: false), grown with
# the policy at stage 2a. As in the three other arms, the policy reads the 921-value Appendix B
# observation and the critic also the 15 privileged values (actor_obs / critic_obs, privileged_obs), and
# observations are normalised (normalize_obs): the arms differ in network and schedule only.
name: locomotion-progressive-quick
seed: 1
# Parkour reward at the quick budget: Extreme Parkour's terms and weights except collision (-1, not -10)
# and action rate (-0.01, not -0.1), the walking weights of both (benchmarks/parkour_reward.py, BENCHMARKS.md
# section 5). With Extreme Parkour's weights a walking policy's steps on the parkour tiles summed below zero
# and the zero clip left no signal: 1.5M steps on the parkour tiles alone drove a walker (flat TLR 10) to stand
# still (flat TLR 0); with these it kept walking (flat 10) and tracked the course. curricula/locomotion-paper.yaml
# keeps Extreme Parkour's weights.
tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Slope-v0, name: Slope, type: walking}
  - {id: dpnet/Go1-Stairs-v0, name: Stairs, type: walking}
  - {id: dpnet/Go1-Flat-v0, name: Flat-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Slope-v0, name: Slope-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Stairs-v0, name: Stairs-Gaps, type: walking, env_kwargs: {gaps: true}}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour, env_kwargs: {reward_weights: &parkour_weights {tracking_goal_vel: 1.5, tracking_yaw: 0.5, lin_vel_z: -1.0, ang_vel_xy: -0.05, orientation: -1.0, dof_acc: -2.5e-7, collision: -1.0, action_rate: -0.01, delta_torques: -1.0e-7, torques: -1.0e-5, hip_pos: -0.5, dof_error: -0.04}}}
  - {id: dpnet/Go1-Climb-v0, name: Climb, type: parkour, env_kwargs: {reward_weights: *parkour_weights}}
  - {id: dpnet/Go1-Hurdle-v0, name: Hurdle, type: parkour, env_kwargs: {reward_weights: *parkour_weights}}
  - {id: dpnet/Go1-TiltedRamp-v0, name: TiltedRamp, type: parkour, env_kwargs: {reward_weights: *parkour_weights}}
env:
  observation: proprio-scandots
  env_kwargs:
    # near-rigid foot contacts, as the paper's PhysX ground: the Menagerie foot's soft pad (the robot's
    # default; the foot sinks ~20 mm at rest) let a walker keep its feet inside the pad as it swung them, so it
    # never stepped over a 5 cm stair (benchmarks/stairs_probe.py, BENCHMARKS.md section 5)
    robot: {foot_solimp: [0.9, 0.95, 0.001]}
    privileged_obs: true
    terrain_curriculum: true
    curriculum_levels: 10
    max_init_level: 2
    tiles: [1, 10]
    commands: {lin_vel_x: [0.0, 1.0], lin_vel_y: [0.0, 0.0], yaw_rate: [0.0, 0.0]}
    command_curriculum: {step: 0.1, threshold: 0.8}
actors:
  count: 2
  envs_per_actor: 128
  unroll_length: 24
  wait_for_new_params: true
learner:
  # two torch threads: the actors wait for new weights (wait_for_new_params) while the learner runs its
  # PPO epochs, so the learner has both cores then (stage 2 of the progressive arm spent 0.39 learner
  # CPU-ms per env step on one thread against the actors' 0.20)
  threads: 2
  batch_size: 256
  epochs: 5
  # one minibatch of the whole 6,144-step batch per epoch (5 gradient steps per batch): with four the
  # adaptive-KL lr sat at 1e-5..4e-4 and walking learnt about four times slower (benchmarks/parkour_reward.py's
  # walking screen, BENCHMARKS.md section 5)
  minibatches: 1
  reward_clip: null
  max_policy_lag: 5
loss:
  discount: 0.99
  lambda_: 0.95
  entropy_cost: 0.01
  baseline_cost: 1.0
  reduction: mean
  policy_loss: ppo-clip
  normalize_advantages: true
optimizer:
  name: adam
  lr: 1.0e-3
  eps: 1.0e-8
  grad_clip: 1.0
  lr_schedule: adaptive-kl
  desired_kl: 0.01
model:
  arch: dpnet-mlp
  normalize_obs: true
  actor_obs: [[0, 921]]
  critic_obs: [[0, 936]]
  encoders:
    - {name: scandots, start: 0, size: 792, hidden: [32, 16]}
    - {name: past_joints, start: 801, size: 96, hidden: [32], out: 16}
  hidden: [128, 96, 64]
  activation: elu
  gating: light
  span: 0
  proc_layers: 3
  gate_layers: 2
  gate_hidden: 32
  shared_trunk: false
  init_log_std: 0.0
curriculum:
  smoothness: {weight: 1.0e-5, epsilon: 0.0}
  # online EWC (one anchor): stage 1's two sub-stages each end in a snapshot, and with one anchor per snapshot
  # the walk anchor (1.5M) pulled the network back from where walk-gaps left it (2.25M): a penalty floor of
  # 0.50 for the whole of stage 2 and a gradient norm of 4.1 at its start. Online, the Fisher adds up and the
  # anchor is the newest: the paper's "EWC of stage 1" (BENCHMARKS.md section 5; Avg.TLR 1.57 -> 2.43, one seed)
  regularizer: {kind: ewc, lambda_: 1.0, fisher_samples: 100, normalize_fisher: false, min_task_steps: 0,
                online: true}
  evaluation: {every_steps: 3_000_000, episodes: 10, actors: 1, greedy: true}
  stages:
    - name: walk
      steps: 1_500_000
      role: atomic
      rotate_every_steps: 98_304
      tasks: [{task: Flat}, {task: Slope}, {task: Stairs}]
    - name: walk-gaps
      steps: 750_000
      role: atomic
      rotate_every_steps: 98_304
      tasks: [{task: Flat-Gaps}, {task: Slope-Gaps}, {task: Stairs-Gaps}]
    - name: parkour-a
      steps: 1_500_000
      role: compositional
      regularize: true
      weight_decay: 1.0e-4
      grow: dpnet
      grow_model: {span: 3}
      rotate_every_steps: 98_304
      tasks:
        - {task: Flat, share: 4}
        - {task: Slope, share: 4}
        - {task: Stairs, share: 4}
        - {task: Gap, share: 9}
        - {task: Climb, share: 9}
    - name: parkour-b
      steps: 2_250_000
      role: compositional
      regularize: true
      weight_decay: 1.0e-4
      rotate_every_steps: 98_304
      tasks:
        - {task: Flat, share: 4}
        - {task: Slope, share: 4}
        - {task: Stairs, share: 4}
        - {task: Gap, share: 4.5}
        - {task: Climb, share: 4.5}
        - {task: Hurdle, share: 4.5}
        - {task: TiltedRamp, share: 4.5}
