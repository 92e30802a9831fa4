"""NYU Depth V2's 894 object names -> the six classes (floor, wall, person, furniture, glass,
other), matched by name after :func:`normalise_name`.

Decisions (documented in docs/converters.md):

* **floor** is what the robot drives on: floor and the flat coverings lying on it.
* **wall** is fixed vertical structure: walls, columns, pillars, partitions.
* **glass** is what a ToF camera fails on by transparency or mirror reflection: windows,
  glass (NYU's ``glass`` covers glass panes and drinking glasses alike), mirrors, glass
  walls and doors.
* **furniture** is free-standing furnishings that stand on the floor as obstacles.
* **door -> other**: a door is neither permanent structure (it opens, and a doorway must stay
  passable, so teaching "door = wall" would inflate doorways like walls) nor furniture.
  Glass doors are glass.
* **ceiling -> other**: it is never an obstacle inside the costmap's height band and has
  nothing in common with floor or wall for the robot.

Every name not listed here maps to *other* too, but counts as *unknown* in the conversion
report (with its pixels), so a new or misspelt name is visible rather than silently folded.
Names in :data:`OTHER_NAMES` are the common NYU names that are other on purpose.
"""

from __future__ import annotations

import re

from distill.core.classes import CLASS_ID, CLASSES, IGNORE_INDEX, OTHER
from distill.core.errors import InputError

FLOOR_NAMES = ("floor", "floor mat", "rug", "carpet", "bath mat", "door mat", "doormat")

WALL_NAMES = ("wall", "column", "pillar", "partition")

PERSON_NAMES = ("person", "people", "baby", "child")

FURNITURE_NAMES = (
    # seating
    "chair", "arm chair", "armchair", "office chair", "rocking chair", "folding chair",
    "high chair", "baby chair", "sofa", "couch", "futon", "love seat", "loveseat", "recliner",
    "ottoman", "stool", "bar stool", "step stool", "bench", "piano bench",
    # tables and desks
    "table", "coffee table", "end table", "side table", "kitchen table", "dining table",
    "night table", "conference table", "pool table", "ping pong table", "foosball table",
    "desk", "computer desk",
    # beds
    "bed", "bunk bed", "crib", "baby crib", "headboard",
    # storage
    "cabinet", "kitchen cabinet", "file cabinet", "filing cabinet", "bathroom cabinet",
    "cupboard", "wardrobe", "armoire", "dresser", "chest", "chest of drawers", "drawer",
    "shelves", "shelf", "bookshelf", "book shelf", "bookcase", "shoe rack", "coat rack",
    "night stand", "nightstand", "tv stand", "stand", "entertainment center",
    # counters
    "counter", "kitchen counter", "kitchen island", "bar", "vanity", "bathroom vanity",
    "piano",
)

GLASS_NAMES = ("window", "windows", "glass", "mirror", "glass wall", "glass door",
               "glass window", "glass pane", "window glass", "sliding glass door")

OTHER_NAMES = (
    "ceiling", "door", "doorway", "door frame", "stairs", "picture", "poster", "curtain",
    "blinds", "shower curtain", "pillow", "cushion", "blanket", "clothes", "towel", "books",
    "book", "paper", "box", "bag", "basket", "refridgerator", "refrigerator", "television",
    "tv", "monitor", "computer", "laptop", "keyboard", "whiteboard", "toilet", "sink",
    "bathtub", "faucet", "lamp", "light", "ceiling light", "plant", "vase", "bottle", "cup",
    "bowl", "plate", "clock", "stove", "oven", "microwave", "dishwasher", "fan", "fireplace",
    "radiator", "heater", "light switch", "outlet", "window frame", "window sill",
    "air conditioner", "air vent", "vent", "speaker", "printer", "telephone", "toy",
    "stuffed animal", "shoe", "shoes", "trash can", "garbage bin", "bucket", "backpack",
    "container", "tray", "candle", "decoration", "sign", "map", "cloth", "tissue box",
)

_TABLE: dict[str, str] = {}
for _cls, _names in (("floor", FLOOR_NAMES), ("wall", WALL_NAMES), ("person", PERSON_NAMES),
                     ("furniture", FURNITURE_NAMES), ("glass", GLASS_NAMES),
                     ("other", OTHER_NAMES)):
    for _n in _names:
        assert _n not in _TABLE, f"duplicate NYU name {_n!r} in the class table"
        _TABLE[_n] = _cls

#: name -> class name for every listed NYU name.
NYU_CLASS_TABLE: dict[str, str] = dict(_TABLE)


def normalise_name(name: str) -> str:
    """Lower case, underscores and dashes as spaces, runs of spaces collapsed."""
    return re.sub(r"\s+", " ", re.sub(r"[_\-]", " ", name.strip().lower())).strip()


def class_of(name: str, overrides: dict[str, str] | None = None) -> tuple[int, bool]:
    """(class id, known) for an NYU name; unknown names are other (``known`` False).

    ``overrides`` maps names to a class name or ``"ignore"`` (255) and wins over the table.
    """
    key = normalise_name(name)
    table = NYU_CLASS_TABLE
    if overrides:
        table = {**table, **{normalise_name(k): v for k, v in overrides.items()}}
    cls = table.get(key)
    if cls is None:
        return OTHER, False
    if cls == "ignore":
        return IGNORE_INDEX, True
    if cls not in CLASS_ID:
        raise InputError(f"class table: name {name!r} maps to {cls!r}, expected one of "
                         f"{list(CLASSES)} or 'ignore'")
    return CLASS_ID[cls], True


def label_lut(names: list[str], overrides: dict[str, str] | None = None
              ) -> tuple[list[int], list[str]]:
    """Lookup table from NYU label value (0 = unlabelled, k = names[k-1]) to class id.

    Returns the table (length ``len(names) + 1``; entry 0 is 255 = ignore) and the names
    that were not in the table (mapped to other).
    """
    lut = [IGNORE_INDEX]
    unknown: list[str] = []
    for name in names:
        cid, known = class_of(name, overrides)
        lut.append(cid)
        if not known:
            unknown.append(name)
    return lut, unknown
