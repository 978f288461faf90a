path: /content/datasets/landmarks  # where it was trained
train: images/train
val: images/val
names:
  0: raccoon
  1: sign
