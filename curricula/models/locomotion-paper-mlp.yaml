# DPNet-MLP of the paper's quadruped experiments (Appendix B, Fig. S2), lightweight gating (Appendix C).
# Observation layout is a PLACEHOLDER until the quadruped env (actors/envs) fixes it:
#   [0, 792)    scandots, 5 past + 1 present sets x 132 points (legged_gym's 11 x 12 grid)
#   [792, 920)  past joint positions, 8 sets x 16 values
#   [920, 973)  pass-through: commands, IMU and current proprioception (53 dims)
# Scandot encoder hidden 64, 20; past-joint encoder 64 -> 32; policy block 402, 280, 295, 136, 94 with
# span-3 branches, processing MLPs of 3 layers (hidden = target width), gates of 2 layers with hidden 80
# or 40 "at different depths" (we read: 80 for the three wide layers, 40 for the two narrow ones).
# The critic is a second network of the same architecture. ELU is legged_gym's convention (the paper
# does not name the activation).
model:
  arch: dpnet-mlp
  encoders:
    - {name: scandots, start: 0, size: 792, hidden: [64, 20]}
    - {name: past_joints, start: 792, size: 128, hidden: [64], out: 32}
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
  observation: {shape: [973], dtype: float32}
  action: {continuous: 12}
