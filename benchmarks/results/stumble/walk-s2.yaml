# benchmarks/stairs_stumble.py: walk, seed 2 (see its docstring)
name: walk-s2
seed: 2
tasks:
- id: dpnet/Go1-Flat-v0
  name: Flat
  type: walking
- id: dpnet/Go1-Slope-v0
  name: Slope
  type: walking
- id: dpnet/Go1-Stairs-v0
  name: Stairs
  type: walking
env:
  observation: proprio-scandots
  env_kwargs:
    robot:
      foot_solimp:
      - 0.9
      - 0.95
      - 0.001
    privileged_obs: true
    terrain_curriculum: true
    curriculum_levels: 10
    max_init_level: 2
    tiles:
    - 1
    - 10
    commands:
      lin_vel_x:
      - 0.0
      - 1.0
      lin_vel_y:
      - 0.0
      - 0.0
      yaw_rate:
      - 0.0
      - 0.0
    command_curriculum:
      step: 0.1
      threshold: 0.8
actors:
  count: 2
  envs_per_actor: 128
  unroll_length: 24
  wait_for_new_params: true
learner:
  threads: 2
  batch_size: 256
  epochs: 5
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
  lr: 0.001
  eps: 1.0e-08
  grad_clip: 1.0
  lr_schedule: adaptive-kl
  desired_kl: 0.01
model:
  arch: dpnet-mlp
  normalize_obs: true
  actor_obs:
  - - 0
    - 921
  critic_obs:
  - - 0
    - 936
  encoders:
  - name: scandots
    start: 0
    size: 792
    hidden:
    - 32
    - 16
  - name: past_joints
    start: 801
    size: 96
    hidden:
    - 32
    out: 16
  hidden:
  - 128
  - 96
  - 64
  activation: elu
  gating: light
  span: 0
  proc_layers: 3
  gate_layers: 2
  gate_hidden: 32
  shared_trunk: false
  init_log_std: 0.0
curriculum:
  evaluation:
    every_steps: 3000000
    episodes: 10
    actors: 1
    greedy: true
  stages:
  - name: walk
    steps: 2250000
    role: atomic
    rotate_every_steps: 98304
    tasks:
    - task: Flat
    - task: Slope
    - task: Stairs
