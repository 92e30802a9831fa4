"""map_server maps and ground-truth occupancy on arbitrary grids."""

from __future__ import annotations

import numpy as np
import pytest

from distill.data.occupancy_map import FREE, OCCUPIED, UNKNOWN, MapError, OccupancyMap
from distill.data.true_occupancy import Grid, rasterise_boxes, read_dynamic, true_grid


def test_round_trip_keeps_occupied_free_and_unknown(tmp_path):
    grid = np.array([[OCCUPIED, FREE, UNKNOWN], [FREE, FREE, OCCUPIED]], np.int8)
    OccupancyMap(grid, 0.05, (1.0, -2.0, 0.0)).save(tmp_path / "map.yaml")
    back = OccupancyMap.load(tmp_path / "map.yaml")
    assert np.array_equal(back.grid, grid) and back.origin == (1.0, -2.0, 0.0)
    import cv2

    pgm = cv2.imread(str(tmp_path / "map.pgm"), cv2.IMREAD_GRAYSCALE)
    # map_server: the image's first row is the top (max y) of the map
    assert pgm[0].tolist() == [254, 254, 0] and pgm[1].tolist() == [0, 254, 205]


def test_bad_map_files_are_named(tmp_path):
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="m.pgm: missing"):
        OccupancyMap.load(tmp_path / "m.yaml")
    with pytest.raises(MapError, match="none.yaml: map YAML not found"):
        OccupancyMap.load(tmp_path / "none.yaml")
    (tmp_path / "list.yaml").write_text("[1, 2]\n")
    with pytest.raises(MapError, match="list.yaml: expected a mapping, got list"):
        OccupancyMap.load(tmp_path / "list.yaml")


def test_true_grid_is_conservative_on_misaligned_coarser_grids():
    fine = Grid((0.0, 0.0), (40, 40), 0.05)
    pane = rasterise_boxes(fine, np.array([[0.2, 0.98]]), np.array([[1.0, 0.99]]))  # 1 cm
    m = OccupancyMap(pane.astype(np.int8), 0.05, (0.0, 0.0, 0.0))
    coarse = Grid((0.025, 0.025), (8, 8), 0.25)  # offset by half a map cell
    rows = np.flatnonzero(true_grid(m, None, coarse).any(1))
    assert rows.tolist() == [3]  # y in [0.775, 1.025)
    same = true_grid(m, None, fine)
    assert np.array_equal(same, pane)  # identical grids: nothing gained or lost


def test_dynamic_objects_respect_the_height_band(tmp_path):
    path = tmp_path / "dynamic.csv"
    path.write_text("index,object,class,cx,cy,radius,z0,z1\n"
                    "0,0,2,0.5,0.5,0.1,0.0,1.7\n0,1,2,1.5,1.5,0.1,2.2,2.5\n")
    dyn = read_dynamic(path)[0]
    m = OccupancyMap(np.zeros((40, 40), np.int8), 0.05, (0.0, 0.0, 0.0))
    occ = true_grid(m, dyn, Grid((0.0, 0.0), (40, 40), 0.05))
    assert occ[10, 10] and not occ[30, 30]  # the second object floats above the band
    path.write_text("index,object,class,cx,cy,radius,z0,z1\n0,0,2,a,0.5,0.1,0,1\n")
    with pytest.raises(ValueError, match="dynamic.csv:2: bad row"):
        read_dynamic(path)
