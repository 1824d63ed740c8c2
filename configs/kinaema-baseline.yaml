# Kinaema baseline: the paper-size student trained on L_RPE alone (lambda = 0),
# no teacher needed.
model:
  student:
    kind: kinaema
distill:
  min_len: 50
  max_len: 200
  segments: 4
  weight: 0.0
  epochs: 400
  out: runs/kinaema-baseline
train:
  epochs: 400
