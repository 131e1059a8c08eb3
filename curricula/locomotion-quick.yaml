# Quick locomotion run for a 2-core CPU: the Go1 learns forward velocity tracking on flat ground (the first,
# atomic stage of locomotion-paper.yaml, with the smoothness reward) in 4e6 steps, 5-13 minutes on 2 cores
# (2 actors x 128 robots and the learner share them: 14,200 env steps/s on the fastest 2-core host measured,
# ~5,000 on the slowest).
#
# The recipe is rsl_rl's PPO through the actor-learner pipe (BENCHMARKS.md, issue 6, session 3, has the
# measurements behind each choice):
# - PPO: 5 epochs x 4 minibatches of random steps per batch of 256 robot trajectories x 24 steps, the
#   V-trace targets computed once per batch; actors wait for the new parameters between unrolls (on-policy);
#   advantage normalisation; adaptive-KL learning rate (desired KL 0.01); entropy 0.01; std starts at 1.0;
# - an asymmetric critic: the environment appends the base linear and joint velocities (privileged_obs) that
#   only the critic reads (model.critic_obs); the policy reads the Appendix B observation;
# - neither network reads the 792 scandots here: on flat ground they all hold the same base height, and
#   792 copies of one input made the policy's means run away (the slope and stairs stages need them);
# - commands are forward only, vx ~ U(0, 1) m/s (zeroed below 0.2), no lateral or turning command: what
#   this budget can learn (the full ranges of the paper config learn far slower in the probe).
name: locomotion-quick
seed: 1
tasks:
  - id: dpnet/Go1-Flat-v0
    name: Flat
    type: walking
    # legged_gym's walking weights without the thigh/calf collision term: with the bundled Go1 model as it
    # was when this config was measured, two of its calf capsules touched the ground while the robot stood
    # in its default pose (the term read -0.04 per step at rest), which left every clipped step at zero
    # reward and nothing to learn. The robot model now ends the lower calf above the foot (robot.py), so
    # the term is honest again; it stays off here so that this config's measured figures stand.
    env_kwargs:
      privileged_obs: true
      commands: {lin_vel_x: [0.0, 1.0], lin_vel_y: [0.0, 0.0], yaw_rate: [0.0, 0.0]}
      reward_weights: {tracking_lin_vel: 1.0, tracking_ang_vel: 0.5, lin_vel_z: -2.0, ang_vel_xy: -0.05,
                       torques: -2.0e-4, dof_acc: -2.5e-7, collision: 0.0, action_rate: -0.01,
                       feet_air_time: 1.0, dof_pos_limits: -10.0}
env:
  observation: proprio-scandots
actors:
  count: 2
  envs_per_actor: 128
  unroll_length: 24
  wait_for_new_params: true
learner:
  # two torch threads: the actors wait for new weights (wait_for_new_params) while the learner runs its PPO
  # epochs, so the learner has both cores then: 4M steps in 282 s against 371 s with one thread, the same
  # tracking curve (benchmarks/pipeline_speed.py, BENCHMARKS.md "The locomotion pipeline")
  threads: 2
  batch_size: 256
  epochs: 5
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
  normalize_advantages: true
optimizer:
  name: adam
  lr: 1.0e-3
  eps: 1.0e-8
  grad_clip: 1.0
  lr_schedule: adaptive-kl
  desired_kl: 0.01
# Observation values (actors/envs/quadruped/observations.py): 0-791 scandots, 792-794 commands, 795-800 IMU,
# 801-896 joint history, 897-920 past actions, 921-935 privileged (base linear and joint velocities).
model: {arch: mlp, hidden: [256, 128], normalize_obs: true, init_log_std: 0.0,
        actor_obs: [[792, 921]], critic_obs: [[792, 936]], policy_head_gain: null, value_head_gain: null}
curriculum:
  # alpha_smooth per policy step. The legged_gym task terms are scaled by dt (tracking_lin_vel: at best
  # 1.0 x 0.02 = 0.02 per step), while r_smooth sums 12 squared joint-target accelerations per step
  # (about 70 at the initial noise, std 1): 1e-5 keeps the penalty at a few percent of the tracking reward.
  smoothness: {weight: 1.0e-5}
  evaluation: {every_steps: 2_000_000, episodes: 10, actors: 1, greedy: true}
  stages:
    - name: walk-flat
      steps: 4_000_000
      role: atomic
      tasks: [{task: Flat}]
