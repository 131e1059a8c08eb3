# DPNet from the start on all seven terrains at the quick budget (the network of the progressive arm after
# growth, span 3, trained in parallel from step 0): no smoothness reward, no EWC, no growth.
# Same budget, actors, terrain and command curricula as locomotion-progressive-quick.yaml (6M steps, 2 actors x
# 128 robots rotating over the stage's tasks every 98,304 steps; see its header), one of the four arms of
# benchmarks/locomotion_compare.py. Policy on the 921-value observation, critic also on the 15 privileged
# values, normalised observations: as in the other arms.
name: locomotion-dpnet-parallel-quick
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
  span: 3
  proc_layers: 3
  gate_layers: 2
  gate_hidden: 32
  shared_trunk: false
  init_log_std: 0.0
curriculum:
  evaluation: {every_steps: 3_000_000, episodes: 10, actors: 1, greedy: true}
  stages:
    - name: all
      steps: 6_000_000
      role: atomic
      rotate_every_steps: 98_304
      tasks: [{task: Flat}, {task: Slope}, {task: Stairs}, {task: Gap}, {task: Climb}, {task: Hurdle},
              {task: TiltedRamp}]
