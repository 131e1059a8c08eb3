# Table 2 row 1 (Arch MLP): the plain backbone, no branches and no gates.
# Generated from ../locomotion-quick-mlp.yaml with only these keys changed: span: 0, backbone_gating: false.
# The same keys turn any dpnet-mlp or dpnet-cnn block into this variant.
model:
  arch: dpnet-mlp
  encoders:
  - name: scandots
    start: 0
    size: 792
    hidden: [32, 16]
  - name: past_joints
    start: 801
    size: 96
    hidden: [32]
    out: 16
  hidden: [128, 96, 64]
  activation: elu
  gating: light
  span: 0
  proc_layers: 3
  gate_layers: 2
  gate_hidden: 32
  shared_trunk: false
  init_log_std: 0.0
  backbone_gating: false
example_spaces:
  observation:
    shape: [921]
    dtype: float32
  action: {continuous: 12}
