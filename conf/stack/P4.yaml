# P4: the distilled EfficientViT-B1 student alone: metric depth and its own segmentation
# head, which labels the class-aware inflation. backend.kind=onnx backend.path=export/<bundle>.
name: P4
depth: student
detector: false
segmenter: false
