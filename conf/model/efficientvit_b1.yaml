# The paper's student (V4 onward): EfficientViT-B1 encoder + two transposed-conv decoders.
# 5.32 M parameters (encoder 4.64 M, decoders and heads 0.67 M; the paper reports 5.31 M).
# Keys are distill.models.student.StudentConfig fields; see docs/student.md.
backbone: efficientvit_b1      # timm model name; features at strides 4, 8, 16, 32 are used
pretrained: null               # local state dict / checkpoint file; nothing is downloaded
decoder: transposed_conv       # distill.models.registry name
decoder_channels: [80, 56, 32] # decoder widths at strides 16, 8, 4 (each of the two decoders)
num_classes: 6                 # floor, wall, person, furniture, glass, other
max_depth: null                # metres; null = plain ReLU, a number clamps to [0, max_depth]
init_depth: 2.0                # initial depth-head bias (metres): the ReLU starts active
backbone_kwargs: {}            # more timm.create_model arguments, e.g. {drop_path_rate: 0.05}
uncertainty: false             # a third head: log of the expected |depth error| (docs/student.md)
