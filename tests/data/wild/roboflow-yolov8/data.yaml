train: ../train/images
val: ../valid/images
test: ../test/images

nc: 2
names: ['raccoon', 'sign']

roboflow:
  workspace: lwb
  project: raccoon-demo
  version: 1
  license: MIT
  url: https://universe.roboflow.com/lwb/raccoon-demo/dataset/1
