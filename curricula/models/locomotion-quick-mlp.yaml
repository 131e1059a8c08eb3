# Compact DPNet-MLP for the quick locomotion curricula on a 2-core CPU, on the same 921-float
# observation as locomotion-paper-mlp.yaml (actors/envs/quadruped/observations.py owns the layout):
# smaller scandot and joint encoders, policy block 128, 96, 64 with span-3 lightweight branches as in
# the paper's network.
model:
  arch: dpnet-mlp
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
example_spaces:
  observation: {shape: [921], dtype: float32}
  action: {continuous: 12}
