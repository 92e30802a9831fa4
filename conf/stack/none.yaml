# No named perception stack: backend.* and semantics.* say what runs.
name: null
depth: null
detector: false
segmenter: false
