# An ONNX depth model, e.g. a Depth Anything V2 export:
#   distill label teacher=onnx teacher.path=models/da2_small.onnx store=data/corridor
type: onnx
path: ???                # the .onnx file
kind: relative_disparity # metric_depth | relative_depth | relative_disparity (DA V2: disparity)
output: null             # output name; null = the first
name: null               # recorded in dataset.yaml; null = the file's stem
device: cpu              # cpu | cuda (onnxruntime-gpu; under torchrun each rank its own GPU)
threads: null            # ONNX Runtime's threads on the CPU; null = all cores (give 1 to each
                         # of N processes sharing N cores)
input:                   # distill/teachers/base.py: TeacherInput (a fixed-size export sets size)
  size: null
  short_side: 518        # Depth Anything: 518-pixel short side, multiples of 14
  multiple_of: 14
  mean: [0.485, 0.456, 0.406]
  std: [0.229, 0.224, 0.225]
  interpolation: cubic
  keep_aspect_ratio: null  # with size: scale both sides by the factor nearer 1 (DPT's rule)
  rescale_factor: null     # null: 1/255
  backend: null            # null / opencv: cv2 resampling; transformers: as its processor
