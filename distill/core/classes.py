"""The six semantic classes shared by labels, the student's segmentation head and the runtime."""

CLASSES: tuple[str, ...] = ("floor", "wall", "person", "furniture", "glass", "other")
CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}
NUM_CLASSES = len(CLASSES)
IGNORE_INDEX = 255

FLOOR, WALL, PERSON, FURNITURE, GLASS, OTHER = range(NUM_CLASSES)
