# Span study (Sec. 4.2): N = 3.
# Generated from ../locomotion-quick-mlp.yaml with only these keys changed: span: 3, shortcuts: true, self_dilation: true, backbone_gating: true, branch_gating: true.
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
  span: 3
  proc_layers: 3
  gate_layers: 2
  gate_hidden: 32
  shared_trunk: false
  init_log_std: 0.0
  shortcuts: true
  self_dilation: true
  backbone_gating: true
  branch_gating: true
example_spaces:
  observation:
    shape: [921]
    dtype: float32
  action: {continuous: 12}
