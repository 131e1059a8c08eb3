# Quick locomotion run for a 2-core CPU: flat-ground walking only (the first, atomic stage of
# locomotion-paper.yaml) with the smoothness reward, a small plain MLP (the Gaussian head is chosen
# automatically for the Box action space), 6e6 steps.
#
# Budget arithmetic: measured here, 2 actors x 32 robots and the learner on 2 cores run about 9,500 env
# steps/s (early episodes are short: robots fall), so 6e6 steps take about 11 minutes. Evaluation every 2e6
# steps (plus start and end), 10 episodes of at most 1000 steps on
# one actor.
name: locomotion-quick
seed: 1
tasks:
  - id: dpnet/Go1-Flat-v0
    name: Flat
    type: walking
    # legged_gym's walking weights without the thigh/calf collision term: with the bundled Go1 model
    # two of its calf capsules touch the ground while the robot stands in its default pose (the term
    # reads -0.04 per step at rest), which left every clipped step at zero reward and nothing to learn
    env_kwargs:
      reward_weights: {tracking_lin_vel: 1.0, tracking_ang_vel: 0.5, lin_vel_z: -2.0, ang_vel_xy: -0.05,
                       torques: -2.0e-4, dof_acc: -2.5e-7, collision: 0.0, action_rate: -0.01,
                       feet_air_time: 1.0, dof_pos_limits: -10.0}
env:
  observation: proprio-scandots
actors:
  count: 2
  envs_per_actor: 32
  unroll_length: 24
learner:
  batch_size: 32
  reward_clip: null
  max_policy_lag: 5
loss:
  discount: 0.99
  lambda_: 0.95
  entropy_cost: 0.0   # no entropy bonus: raw V-trace advantages here are ~0.01 per step (legged_gym scales
                      # task rewards by dt) and an 0.01 bonus on a 12-dim Gaussian pushed the std up until robots fell
  baseline_cost: 1.0
  reduction: mean
  policy_loss: ppo-clip
optimizer:
  name: adam
  lr: 1.0e-3
  eps: 1.0e-8
  grad_clip: 1.0
model: {arch: mlp, hidden: [128, 128], normalize_obs: true, init_log_std: -1.0, mean_limit: 2.0}   # running mean/std of the 921 inputs;
# initial action std 0.37 (x action_scale 0.25 = 0.09 rad of joint-target noise); the mean is bounded to
# +-2 (0.5 rad): unbounded, it diverged to |a| of 40-80 and the robots fell in 5 steps
curriculum:
  # alpha_smooth per policy step. The legged_gym task terms are scaled by dt (tracking_lin_vel: at best
  # 1.0 x 0.02 = 0.02 per step), while r_smooth sums 12 squared joint-target accelerations per step
  # (about 10 at the initial noise): 1e-4 keeps the penalty at a few percent of the tracking reward.
  smoothness: {weight: 1.0e-4}
  evaluation: {every_steps: 2_000_000, episodes: 10, actors: 1, greedy: true}
  stages:
    - name: walk-flat
      steps: 6_000_000
      role: atomic
      tasks: [{task: Flat}]
