# Table 2 rows 5-7: the full DPNet (rows 6-7 differ only in training: EWC, smoothness).
# Generated from ../locomotion-paper-mlp.yaml with only these keys changed: span: 3, shortcuts: true, self_dilation: true, backbone_gating: true, branch_gating: true.
# The same keys turn any dpnet-mlp or dpnet-cnn block into this variant.
model:
  arch: dpnet-mlp
  encoders:
  - name: scandots
    start: 0
    size: 792
    hidden: [64, 20]
  - name: past_joints
    start: 801
    size: 96
    hidden: [64]
    out: 32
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
  observation:
    shape: [921]
    dtype: float32
  action: {continuous: 12}
