# Quick locomotion run for a 2-core CPU: flat-ground walking only (the first, atomic stage of
# locomotion-paper.yaml) with the smoothness reward, a small plain MLP (the Gaussian head is chosen
# automatically for the Box action space), 2e6 steps.
#
# Budget arithmetic: the Go1 batch steps about 5000-7500 env steps/s on one core without a policy; with the
# policy on 2 actors x 32 envs and the learner sharing 2 cores expect roughly 2000 steps/s, so 2e6 steps take
# about 15-20 minutes. Evaluation every 5e5 steps (plus start and end), 10 episodes of at most 1000 steps on
# one actor.
name: locomotion-quick
seed: 1
tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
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
  entropy_cost: 0.01
  baseline_cost: 1.0
  reduction: mean
  policy_loss: ppo-clip
optimizer:
  name: adam
  lr: 1.0e-3
  eps: 1.0e-8
  grad_clip: 1.0
model: {arch: mlp, hidden: [128, 128], normalize_obs: true}   # running mean/std of the 921 inputs
curriculum:
  smoothness: {weight: 0.01}   # PLACEHOLDER alpha_smooth, as locomotion-paper.yaml
  evaluation: {every_steps: 500_000, episodes: 10, actors: 1, greedy: true}
  stages:
    - name: walk-flat
      steps: 2_000_000
      role: atomic
      tasks: [{task: Flat}]
