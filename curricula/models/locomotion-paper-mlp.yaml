# DPNet-MLP of the paper's quadruped experiments (Appendix B, Fig. S2), lightweight gating (Appendix C).
# Observation layout of actors/envs/quadruped/observations.py (921 floats; that module owns it, keep
# the slices below in step with its OBS_LAYOUT):
#   [0, 792)    scandots, 1 present + 5 past sets x 132 points       -> encoder, hidden 64, 20
#   [792, 801)  commands (3), IMU (6)                                  -> passed through
#   [801, 897)  joint positions, present + 7 past sets x 12 joints     -> encoder 64 -> 32 (the paper's
#               "8 sets of historical joint positions", 16 values each on its robot)
#   [897, 921)  the last two actions                                   -> passed through
# Policy block 402, 280, 295, 136, 94 with span-3 branches, processing MLPs of 3 layers (hidden = target
# width), gates of 2 layers with hidden 80 or 40 "at different depths" (we read: 80 for the three wide
# layers, 40 for the two narrow ones). The critic is a second network of the same architecture. ELU is
# legged_gym's convention (the paper does not name the activation).
model:
  arch: dpnet-mlp
  encoders:
    - {name: scandots, start: 0, size: 792, hidden: [64, 20]}
    - {name: past_joints, start: 801, size: 96, hidden: [64], out: 32}
  hidden: [402, 280, 295, 136, 94]
  activation: elu
  gating: light
  span: 3
  shortcuts: true
  self_dilation: true
  backbone_gating: true
  branch_gating: true
  proc_layers: 3
  gate_layers: 2
  gate_hidden: [80, 80, 80, 40, 40]
  init: {proc_scale: 0.01, gate_scale: 0.01, backbone_gate: 0.99, branch_gate: 0.01}
  shared_trunk: false
  init_log_std: 0.0
example_spaces:
  observation: {shape: [921], dtype: float32}
  action: {continuous: 12}
