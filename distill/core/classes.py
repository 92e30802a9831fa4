"""The six semantic classes shared by labels, the student's segmentation head and the runtime."""

CLASSES: tuple[str, ...] = ("floor", "wall", "person", "furniture", "glass", "other")
CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}
NUM_CLASSES = len(CLASSES)
IGNORE_INDEX = 255

FLOOR, WALL, PERSON, FURNITURE, GLASS, OTHER = range(NUM_CLASSES)


def check_class_names(names, where: str) -> tuple[str, ...]:
    """``names`` as a tuple when every one is one of :data:`CLASSES`; else an
    :class:`~distill.core.errors.InputError` naming ``where`` and the unknown ones."""
    from distill.core.errors import InputError

    names = tuple(str(n) for n in names)
    unknown = sorted({n for n in names if n not in CLASS_ID})
    if unknown:
        raise InputError(f"{where}: unknown classes {unknown}; ours are {list(CLASSES)}")
    return names
