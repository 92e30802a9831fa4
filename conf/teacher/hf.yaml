# A Hugging Face transformers depth model saved in a local folder (save_pretrained):
#   distill label teacher=hf teacher.path=models/depth-anything-v2-small store=data/corridor
# needs: pip install 'bootstrap-distill[teachers]'
type: hf
path: ???                # folder with config.json and the weights
kind: relative_disparity
name: null
device: cpu              # cpu | cuda (under torchrun: each rank on its own GPU) | cuda:N
from_preprocessor: true  # fill unset input fields from preprocessor_config.json
input:
  size: null
  short_side: null
  multiple_of: 1
  mean: [0.485, 0.456, 0.406]
  std: [0.229, 0.224, 0.225]
  interpolation: cubic
  keep_aspect_ratio: null  # null: from preprocessor_config.json (else false)
  rescale_factor: null     # null: from preprocessor_config.json (else 1/255)
  backend: null            # null: transformers where the folder has a preprocessor_config.json
                           # (its torchvision resampling in, bicubic out), else opencv
