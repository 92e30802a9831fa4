# distill label: write teacher labels (teacher/NNNNNN.npy) into a frame store.
#   distill label teacher=onnx teacher.path=models/da2_small.onnx store=data/corridor
#   distill label teacher=sim store=data/rooms overwrite=true
#   torchrun --nproc_per_node 4 -m distill label teacher=onnx teacher.device=cuda ...
#   distill label ... shard=3/8          (then, if no shard finished last: finalize=true)
defaults:
  - teacher: sim
  - _self_

store: ???           # the frame store folder
batch_size: 8
overwrite: false     # existing labels are kept (and skipped) unless true
split: null          # label only this split; null = every frame
shard: null          # k/n: label the k-th of n shares (from 0), e.g. a SLURM array's task;
                     # under torchrun each rank takes its own share instead
finalize: false      # true: label nothing, record the teacher once every frame has a label
progress: true
