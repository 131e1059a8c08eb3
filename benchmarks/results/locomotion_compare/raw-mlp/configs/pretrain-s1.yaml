name: lc-pretrain-s1
seed: 1
tasks:
- id: dpnet/Go1-Flat-v0
  name: Flat
  type: walking
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-Slope-v0
  name: Slope
  type: walking
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-Stairs-v0
  name: Stairs
  type: walking
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-Gap-v0
  name: Gap
  type: parkour
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-Climb-v0
  name: Climb
  type: parkour
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-Hurdle-v0
  name: Hurdle
  type: parkour
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
- id: dpnet/Go1-TiltedRamp-v0
  name: TiltedRamp
  type: parkour
  direct_reward: null
  env_kwargs: {}
  max_episode_steps: null
  steps: null
env:
  observation: proprio-scandots
  env_kwargs:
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
  max_episode_steps: null
actors:
  count: 2
  envs_per_actor: 128
  unroll_length: 24
  threads: 1
  wait_for_new_params: true
  param_wait_s: 10.0
  restart_limit: 100
  park_tasks: null
learner:
  batch_size: 256
  device: auto
  threads: 2
  publish_every: 1
  max_policy_lag: 5
  reward_clip: null
  checkpoint_every_s: 60.0
  log_every_s: 10.0
  epochs: 5
  minibatches: 4
  minibatch_unit: steps
  episode_window: 100
loss:
  discount: 0.99
  baseline_cost: 1.0
  entropy_cost: 0.01
  clip_rho_threshold: 1.0
  clip_pg_rho_threshold: 1.0
  lambda_: 0.95
  reduction: mean
  policy_loss: ppo-clip
  ppo_clip: 0.2
  normalize_advantages: true
optimizer:
  name: adam
  lr: 0.001
  eps: 1.0e-08
  alpha: 0.99
  momentum: 0.0
  betas:
  - 0.9
  - 0.999
  weight_decay: 0.0
  grad_clip: 1.0
  lr_schedule: adaptive-kl
  desired_kl: 0.01
  critic_lr_scale: 1.0
  gate_lr_scale: 1.0
  gate_eps: null
model:
  arch: mlp
  hidden:
  - 256
  - 128
  normalize_obs: true
  init_log_std: 0.0
  actor_obs:
  - - 0
    - 921
  critic_obs:
  - - 0
    - 936
  policy_head_gain: null
  value_head_gain: null
curriculum:
  order: explicit
  steps_per_task: 1000000
  cycles: 1
  type_order: []
  interleave: zipper
  stages:
  - name: walk
    steps: 2250000
    tasks:
    - task: Flat
      share: 1.0
    - task: Slope
      share: 1.0
    - task: Stairs
      share: 1.0
    role: atomic
    smoothness_weight: null
    regularize: null
    regularizer:
      kind: none
      lambda_: 100.0
      fisher_samples: 100
      fisher_estimator: expected
      normalize_fisher: false
      normalize_method: norm
      online: false
      online_decay: 1.0
      min_task_steps: 0
      min_task_steps_scope: total
    weight_decay: null
    lr: null
    grow: null
    rotate_every_steps: 98304
    grow_model: {}
  - name: all
    steps: 3750000
    tasks:
    - task: Flat
      share: 1.0
    - task: Slope
      share: 1.0
    - task: Stairs
      share: 1.0
    - task: Gap
      share: 1.0
    - task: Climb
      share: 1.0
    - task: Hurdle
      share: 1.0
    - task: TiltedRamp
      share: 1.0
    role: atomic
    smoothness_weight: null
    regularize: null
    regularizer:
      kind: none
      lambda_: 100.0
      fisher_samples: 100
      fisher_estimator: expected
      normalize_fisher: false
      normalize_method: norm
      online: false
      online_decay: 1.0
      min_task_steps: 0
      min_task_steps_scope: total
    weight_decay: null
    lr: null
    grow: null
    rotate_every_steps: 98304
    grow_model: {}
  regularizer:
    kind: none
    lambda_: 100.0
    fisher_samples: 100
    fisher_estimator: expected
    normalize_fisher: false
    normalize_method: norm
    online: false
    online_decay: 1.0
    min_task_steps: 0
    min_task_steps_scope: total
  smoothness:
    weight: 0.0
    epsilon: 1.0
  evaluation:
    episodes: 10
    every_steps: 3000000
    actors: 1
    greedy: true
    at_start: true
    at_end: true
    final_episodes: 20
    both_modes: true
    actor_timeout_s: 60.0
