# distill label: write teacher labels (teacher/NNNNNN.npy) into a frame store.
#   distill label teacher=onnx teacher.path=models/da2_small.onnx store=data/corridor
#   distill label teacher=sim store=data/rooms overwrite=true
defaults:
  - teacher: sim
  - _self_

store: ???           # the frame store folder
batch_size: 8
overwrite: false     # existing labels are kept (and skipped) unless true
split: null          # label only this split; null = every frame
progress: true
