# Compact DPNet-MLP for the quick locomotion curricula on a 2-core CPU: a flat proprioceptive vector
# (no scandots; add the `encoders:` of locomotion-paper-mlp.yaml when the env provides them), policy
# block 128, 96, 64 with span-3 lightweight branches as in the paper's network.
model:
  arch: dpnet-mlp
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
  observation: {shape: [48], dtype: float32}
  action: {continuous: 12}
