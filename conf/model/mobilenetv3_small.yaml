# The V3 baseline student: MobileNetV3-Small (timm mobilenetv3_small_100) encoder with the
# same decoders as efficientvit_b1; its extra stride-2 feature is skipped (features are
# chosen by stride). 1.64 M parameters (encoder 0.93 M, decoders and heads 0.71 M).
# Keys are distill.models.student.StudentConfig fields; see docs/student.md.
backbone: mobilenetv3_small_100
pretrained: null               # local state dict / checkpoint file; nothing is downloaded
decoder: transposed_conv
decoder_channels: [80, 56, 32] # decoder widths at strides 16, 8, 4
num_classes: 6                 # floor, wall, person, furniture, glass, other
max_depth: null                # metres; null = plain ReLU
init_depth: 2.0                # initial depth-head bias (metres)
backbone_kwargs: {}
uncertainty: false             # a third head: log of the expected |depth error| (docs/student.md)
