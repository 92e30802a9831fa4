"""True occupancy maps in the ROS map_server format (``map.yaml`` + trinary ``map.pgm``).

In memory a map is a (rows, cols) int8 grid, row 0 at the minimum y (like a costmap and
nav_msgs/OccupancyGrid): 1 occupied, 0 free, -1 unknown. On disk the PGM's first row is the
top (maximum y) of the map, 0 = occupied, 254 = free, 205 = unknown (map_server trinary).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from distill.core.errors import InputError

OCCUPIED, FREE, UNKNOWN = 1, 0, -1
_PGM = {OCCUPIED: 0, FREE: 254, UNKNOWN: 205}


class MapError(InputError):
    """A map.yaml / map.pgm pair is missing or malformed; the message names the file."""


@dataclass
class OccupancyMap:
    grid: np.ndarray  # (rows, cols) int8, row 0 = min y
    resolution: float  # metres per cell
    origin: tuple[float, float, float]  # pose of the corner of cell (0, 0): x, y, yaw

    @property
    def shape(self) -> tuple[int, int]:
        return self.grid.shape  # type: ignore[return-value]

    def world_to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) indices of world points (yaw of the origin must be 0)."""
        col = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def save(self, yaml_path: str | os.PathLike, image_name: str = "map.pgm") -> None:
        yaml_path = Path(yaml_path)
        img = np.full(self.grid.shape, _PGM[UNKNOWN], np.uint8)
        img[self.grid == OCCUPIED] = _PGM[OCCUPIED]
        img[self.grid == FREE] = _PGM[FREE]
        cv2.imwrite(str(yaml_path.parent / image_name), np.flipud(img))
        meta = {"image": image_name, "mode": "trinary", "resolution": float(self.resolution),
                "origin": [float(v) for v in self.origin], "negate": 0,
                "occupied_thresh": 0.65, "free_thresh": 0.196}
        yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))

    @classmethod
    def load(cls, yaml_path: str | os.PathLike) -> OccupancyMap:
        """Load a map_server map (trinary or thresholded 'scale'/'raw' images alike)."""
        from distill.runtime.backend import read_yaml

        yaml_path = Path(yaml_path)
        meta = read_yaml(yaml_path, "map YAML", MapError)
        for key in ("image", "resolution", "origin"):
            if key not in meta:
                raise MapError(f"{yaml_path}: missing field '{key}'")
        img_path = yaml_path.parent / meta["image"]
        img = cv2.imread(str(img_path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise MapError(f"{img_path}: missing or not a readable image")
        p = (255 - img.astype(np.float32)) / 255.0
        if meta.get("negate", 0):
            p = 1.0 - p
        try:
            occ_t = float(meta.get("occupied_thresh", 0.65))
            free_t = float(meta.get("free_thresh", 0.196))
            origin = tuple(float(v) for v in meta["origin"])
            resolution = float(meta["resolution"])
        except (TypeError, ValueError) as e:
            raise MapError(f"{yaml_path}: resolution, thresholds and origin must be numbers "
                           f"({e})") from e
        if len(origin) != 3:
            raise MapError(f"{yaml_path}: origin must be [x, y, yaw], got {meta['origin']}")
        grid = np.full(img.shape, UNKNOWN, np.int8)
        grid[p > occ_t] = OCCUPIED
        grid[p < free_t] = FREE
        return cls(np.flipud(grid).copy(), resolution, origin)  # type: ignore[arg-type]
